"""Driving on the robot's own models: the laser shield (``shield``), pure pursuit along a polyline
(``pursuit``), grid planning with one compiled Dijkstra (``planner``) and the zig-zag calibration
driver (``zigzag``). Nothing here reads the truth; the world's runs and the agents both drive
through it."""
