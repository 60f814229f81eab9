"""Layer 3, the simulated world: the vehicle plant (:mod:`augv.world.plant`) and the simulated
vehicle control unit that drives it from the CAN commands (:mod:`augv.world.vcu`)."""
