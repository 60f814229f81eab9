"""Layer 1, the functional core: pure functions and plain data, no I/O, no clock.

Protocol codecs (:mod:`augv.core.protocols`), the local grid, the cost map, the MDT and its
planner, geodesy, configuration sections and the error tree. Everything that varies in time
takes the time as an argument, so the same inputs give the same outputs."""
