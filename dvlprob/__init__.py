"""dvlprob: probabilistic DVL velocity estimation and INS/DVL navigation for AUVs.

Data flows one way: ``data -> dvl (beams) -> estimators -> nav (INS/EKF) -> metrics -> tracking``.
"""

__version__ = "0.1.0"
