"""augv: navigation process of an autonomous unmanned ground vehicle.

Core modules (pure, no I/O, no clock): :mod:`augv.grid`, :mod:`augv.costmap`, :mod:`augv.mdt`,
:mod:`augv.planner`. Shell modules: :mod:`augv.cli` and :mod:`augv.commands`.
"""

__version__ = "0.1.0"
