"""Planning: time parameterisation (and, with the planner issue, RRT-X, grid search,
STL screening and repair). Pure: numpy in, numpy/dataclasses out."""
