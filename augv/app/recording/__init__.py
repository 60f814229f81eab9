"""Run recordings and their replay: the recorder (:mod:`.recorder`) and its channels
(:mod:`.channels`), a simulated run's truth beside the estimate (:mod:`.truth`), the live
Foxglove server that is one of its sinks (:mod:`.live`), the replay of a recording through the
decoders and the frame step (:mod:`.replay`), and candump logs of the bus (:mod:`.can_logs`)."""
