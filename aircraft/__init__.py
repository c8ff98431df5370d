"""One aircraft as a whole: its JSBSim model files (``aircraft/models``) and its
simulated flight controller (:mod:`fdm.flight_controller`)."""
