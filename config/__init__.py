"""The shipped configuration, installed as the package ``augv_config``: the navigation
configuration (``augv.toml``), the CAN message layout (``augv.dbc``) and the scenes and scenarios.
Code finds these files with :func:`importlib.resources.files`, so they are found the same way in a
checkout, an editable install and an installed wheel on the vehicle."""
