"""The vehicle process ``augv run``: the supervisor of the device tasks (:mod:`.supervisor`),
the frame clock (:mod:`.clock`), the process that ties them to the frame step (:mod:`.process`),
systemd's notify protocol (:mod:`.notify`) and the status socket (:mod:`.status`). Its
configuration is :mod:`augv.app.config`, shared with the simulation and the replay."""
