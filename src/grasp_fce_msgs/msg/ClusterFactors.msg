# One fruit cluster seen in one stereo frame: its absolute factor values and
# where to grasp it. Values follow ClusterFactorArray.factor_names (model order).

uint32 id                          # cluster id, unique within the frame (and batch)

float64[] values                   # absolute factor values, article units (mm, deg, g, %, px; docs/factors.md)

# Grasp pose in the robot frame (header.frame_id of the array is the image frame;
# grasp_frame_id names the robot frame the pose is expressed in).
string grasp_frame_id
geometry_msgs/Point grasp_point    # stalk grasp point, m
float64 grasp_yaw                  # gripper rotation about Z, rad

# Stalk geometry in the robot frame (Eq 28-30): A end point on the stalk,
# B where it meets the cluster, E auxiliary point for categories 5-6.
geometry_msgs/Point stalk_a
geometry_msgs/Point stalk_b
geometry_msgs/Point stalk_e
bool has_node
uint8 stalk_category               # 1..6 per Eq 28, 0 = unknown

# Image geometry in the left image (pixels), for viewers.
float32 centroid_u
float32 centroid_v
sensor_msgs/RegionOfInterest bbox
geometry_msgs/Point32[] contour    # x = u, y = v, z unused
