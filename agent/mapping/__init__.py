"""Mapping (pure): camera model and ground projection, semantic grid fusion, cost maps with
the obstacle buffer, and the fields other parts read (distance to obstacles, labels, stop
signs). numpy/OpenCV arrays in, arrays and dataclasses out."""
