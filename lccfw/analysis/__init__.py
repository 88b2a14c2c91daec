"""Analysis: a run directory written (:mod:`.run_dir`) and read back, evaluated on any engine
(:mod:`.evaluate`), tested for robustness (:mod:`.robustness`), compared (:mod:`.comparison`),
replayed and rendered (:mod:`.replay`), a robot checked across engines (:mod:`.parity`) and
imported from a vendor's files (:mod:`.robot_import`), and the plots.
"""
