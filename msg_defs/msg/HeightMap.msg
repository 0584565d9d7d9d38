# The whole terrain as a regular elevation grid.
#
# Cell layout follows nav_msgs/OccupancyGrid: row-major, the column index grows
# along +x of info.origin, the row index along +y; element (row, col) sits at
# elevation[row * info.width + col]. info.origin is the pose of the corner of
# cell (0, 0) in header.frame_id; heights are sampled at cell centres.

std_msgs/Header header

# Grid geometry: resolution in m/cell, width = columns, height = rows.
nav_msgs/MapMetaData info

# Surface height in metres along +z of header.frame_id, one per cell.
float32[] elevation
