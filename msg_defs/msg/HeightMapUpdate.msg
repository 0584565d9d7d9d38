# The cells of a HeightMap that changed, as one axis-aligned sub-rectangle.
#
# Apply to the last HeightMap received on the matching full-map topic: for
# r in [0, height), c in [0, width): map[(y + r) * map.info.width + (x + c)]
# = elevation[r * width + c]. Same frame and layout as HeightMap.

std_msgs/Header header

# Column (x) and row (y) of the rectangle's first cell in the full grid.
uint32 x
uint32 y

# Columns and rows of the rectangle.
uint32 width
uint32 height

# Surface height in metres along +z of header.frame_id, row-major, width * height values.
float32[] elevation
