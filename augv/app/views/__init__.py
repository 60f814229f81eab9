"""What a person looks at: the live terminal view of ``augv watch`` (:mod:`.watch`), the
pictures of the paper's scenes (:mod:`.render`) and of one frame (:mod:`.frame_picture`)."""
