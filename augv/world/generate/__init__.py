"""Procedural worlds nobody tuned on, each certified on the truth (``docs/worlds.md``)."""
