# State of the 4-R(2-SS) parallel robot.
uint8 IDLE = 0
uint8 APPROACH = 1                 # moving to the grasp point A
uint8 GRASP = 2
uint8 LIFT = 3                     # A -> B
uint8 TRANSFER = 4                 # B -> C
uint8 LOWER = 5                    # C -> D
uint8 RELEASE = 6
uint8 RETURN = 7                   # D -> C / home
uint8 FAULT = 8

std_msgs/Header header             # frame_id: robot base frame
string[] joint_names
float64[] joint_positions          # actuator angles, rad
float64[] joint_velocities         # rad/s
geometry_msgs/Point tool_position  # m
float64 tool_yaw                   # rad
uint8 phase
uint32 batch_id
uint32 cluster_id                  # cluster being handled (0 = none)
