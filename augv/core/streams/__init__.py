"""Each device family's stream decoder, written once: what a device publishes, from the session
events and the bytes a driver hears (:mod:`.base`). The drivers, the replay of a recording, the
fast simulation, ``augv decode`` and ``augv convert`` run these same objects; the registry of
families that makes them is :mod:`augv.core.families`."""
