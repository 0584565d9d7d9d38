# An edit of the terrain's heights, applied between two steps (~/modify, and the terrain_edits
# topic for edits nobody waits on). Rules and volumes: docs/MODEL.md, "Terrain edits".

uint8 DIG=0       # lower the covered ground by amount (m, > 0)
uint8 DEPOSIT=1   # raise it by amount (m, > 0)
uint8 FLATTEN=2   # cut and fill it to the height amount (m, header.frame_id)
uint8 SET=3       # write the heights: amount, or a raster's values

uint8 CIRCLE=0    # centre, radius_x
uint8 ELLIPSE=1   # centre, semi-axes radius_x and radius_y, yaw about z
uint8 POLYGON=2   # vertices polygon_x, polygon_y, in order (even-odd rule)
uint8 RASTER=3    # raster_rows x raster_cols cells of raster_resolution, row-major from row 0;
                  # cell (0, 0) centred at centre, rows along +y, columns along +x; its values
                  # replace amount cell by cell (a depth, a thickness or a height)

# header.frame_id must name the terrain frame.
std_msgs/Header header
uint8 operation
uint8 shape
geometry_msgs/Point centre
float64 radius_x
float64 radius_y
float64 yaw
float64[] polygon_x
float64[] polygon_y
float64 amount
uint32 raster_rows
uint32 raster_cols
float64 raster_resolution
float32[] raster
