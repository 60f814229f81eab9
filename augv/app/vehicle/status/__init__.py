"""The live status socket (``docs/status.md``): :mod:`.paths` (where it is, ``[status]``),
:mod:`.codec` (the protocol's objects, pure), :mod:`.server` (the process's side) and
:mod:`.client` (what ``augv status`` and ``augv watch`` use)."""
