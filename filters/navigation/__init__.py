"""Driving on the robot's own models: the laser shield (``shield``), pure pursuit along a polyline
(``pursuit``), grid planning with one compiled Dijkstra (``planner``), driving to one goal point
with the three (``goal``) and the zig-zag calibration driver (``zigzag``). Nothing here reads the
truth; the world's runs, the goal actions and the agents all drive through it."""
