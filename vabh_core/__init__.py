"""vabh_core: synthesis library for the virtual acoustic black hole (VABH).

Pure numpy/scipy/python-control; never imports ROS. Data flows one way:
params → fem → damping → structures → formulation → reduction → controller
→ loop → indicators.
"""

__version__ = "0.1.0"
