"""Run recordings: what goes into them and how they are read back."""
