"""The real-time simulation ``augv sim``: the unmodified vehicle process against the simulated
devices (:mod:`.realtime`, :mod:`.devices`), and what a simulated run shows (:mod:`.pictures`,
:mod:`.table`)."""
