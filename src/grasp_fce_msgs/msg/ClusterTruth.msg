# Ground truth of one simulated cluster, from the world model (not from images).
uint32 id
float64 visible_area_px            # visible area in the left image, pixels
float64 total_area_px              # area if nothing occluded it, pixels
uint32[] resting_on                # ids of clusters this one lies on
uint32 berry_count
geometry_msgs/Point[] berry_centres   # robot frame, m
geometry_msgs/Point stalk_a        # robot frame, m
geometry_msgs/Point stalk_b
geometry_msgs/Point stalk_e
bool has_node
uint8 stalk_category               # Eq 28
float64 stalk_length               # Eq 29, m
geometry_msgs/Vector3 stalk_direction  # Eq 30, unit vector
float64[] factor_values            # true factor values; NaN where the world does not define one
geometry_msgs/Point grasp_point    # true grasp point: midpoint of the graspable stalk segment (A-B, or E-B for categories 5-6), m
float64 grasp_yaw                  # gripper yaw across that segment, rad (perception's convention)
uint32[] supporting                # ids of clusters lying on this one
float64 mass_g                     # true cluster mass, g
