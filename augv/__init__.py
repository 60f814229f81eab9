"""augv: the navigation process of an autonomous unmanned ground vehicle.

Four layers, bottom up, each importing only those below it (an import-linter contract in the
test command holds it so):

1. :mod:`augv.core` — the functional core: protocol decoders and encoders, grid, cost map, MDT,
   planner; pure, deterministic, no I/O and no clock (time is passed in);
2. :mod:`drivers` — device I/O: transports, the one device lifecycle, the drivers, and the
   simulated devices that speak the real protocols (:mod:`drivers.sim`);
3. :mod:`augv.world` — the simulated world: the vehicle plant and its control unit;
4. :mod:`augv.app` — the process and the ``augv`` command line.
"""

__version__ = "0.1.0"
