"""The reserved cost values, in one place (nav2's cost_values.hpp, for float cost maps).

Cost maps hold a cost per metre travelled through each cell. `LETHAL` cells may not be
entered (obstacles and the buffer around them). Unknown cells are not a special value in the
cost map: the builder gives them the configured unknown cost, and the map keeps a `known`
mask beside the costs.
"""

from __future__ import annotations

import math

LETHAL = math.inf
OBSTACLE_PROBABILITY = 0.5  # an obstacle label above this makes a cell an obstacle
