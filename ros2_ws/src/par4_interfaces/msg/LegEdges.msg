# The edges of the four observed legs in one camera image.

std_msgs/Header header     # stamp and frame_id of the image the edges were extracted from
LegEdge[] edges            # 8 entries, leg-major: (1,1), (1,2), (2,1), (2,2), ..., (4,2)
