"""Layer 3, the simulated world: the vehicle plant (:mod:`augv.world.plant`) and the simulated
vehicle control unit that drives it from the CAN commands (:mod:`augv.world.vcu`); scenario files
(:mod:`augv.world.scenario`) and their event timeline (:mod:`augv.world.timeline`); the world and
its sensor models (:mod:`augv.world.world`, the ray-caster :mod:`augv.world.raycast`); fast mode
(:mod:`augv.world.fast`) and the run log and summary (:mod:`augv.world.runlog`)."""
