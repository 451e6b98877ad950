"""Studies of controlled step maps (thesis 2.5, 3.5, 4.4.3.5): the lockstep Monte-Carlo rollout
(:mod:`.robustness`), disturbances (:mod:`.disturbances`), the UKF at the section
(:mod:`.estimation`), walker terrain robustness (:mod:`.walker_robustness`) and basins of
attraction (:mod:`.basin`).

The top layer: it may import every layer below.
"""
