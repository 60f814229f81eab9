"""Layer 2, device I/O: byte transports (serial, pseudo-terminal, TCP), the device lifecycle,
the GPS, laser and CAN drivers, recording and replay, and in :mod:`drivers.sim` the simulated
devices that speak the same protocols."""
