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

# Grasp planner (docs/perception.md, "Grasp-pose planner"; docs/robot.md, "Retries").
# grasp_score: the planner's score of grasp_point/grasp_yaw in mm, the tightest weighted margin excess
# (>= 0: every margin kept; < 0: the pose is predicted to miss one; NaN: not planned, e.g. the midpoint).
float64 grasp_score
# Alternative grasp poses for a retry after a failed grasp, best first, in grasp_frame_id: each differs
# from grasp_point/grasp_yaw and from every alternative before it by more than the planner's
# alternative_min_shift_mm in the point or alternative_min_yaw_deg in yaw. The three arrays have one
# entry per alternative; empty: none (method midpoint, or alternatives 0).
geometry_msgs/Point[] alternative_grasp_points
float64[] alternative_grasp_yaws   # rad
float64[] alternative_grasp_scores # mm, as grasp_score
# Pile order (docs/perception.md, "Pile order"): ids of the clusters of this array that stereo sees
# lying on this one (higher along their shared border); grasping this one first would pin or drop them.
uint32[] lying_on_it
# How many regions without a visible stalk (seen, not published: not in this array) stereo sees lying
# on this one the same way: grasping this one would drop them (the robot's cycle.pile_order_unpublished).
uint32 unpublished_lying_on_it
# Pixels of this cluster's region in the left image (its visible area as segmented; 0 = unknown). The robot
# compares it between frames: a cluster that failed as pinned and is seen with the same area after a pick
# elsewhere most likely still has the same cluster lying on it (the robot's cycle.pinned_retry_area_change).
uint32 visible_area_px
