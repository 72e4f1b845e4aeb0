# Result of one pick.
uint8 SUCCESS = 0
uint8 FAILED_FINGER_COLLISION = 1  # the fingers would hit another cluster
uint8 FAILED_STALK_TOO_SHORT = 2
uint8 FAILED_STALK_TOO_LOW = 3
uint8 FAILED_PINNED = 4            # another cluster rests on it
uint8 REFUSED_UNREACHABLE = 5
uint8 REFUSED_STALE = 6
uint8 REFUSED_DUPLICATE = 7
uint8 FAILED_NOT_FOUND = 8         # no cluster at the target in the world

std_msgs/Header header
uint32 batch_id
uint32 cluster_id
uint32 priority
uint8 result
bool success
uint32[] damaged_cluster_ids       # clusters damaged by this pick (an upper one falling)
float64 cycle_time                 # s from start of approach to return
string detail
