# Ranked grasp targets for one frame, first grasp first.
std_msgs/Header header             # copied from the ClusterFactorArray
uint32 batch_id
string method                      # "improved_fce" or "existing_fce"
string ordering                    # rule that produced the total order
float64 evaluation_time            # s spent evaluating this frame
GraspTarget[] targets
