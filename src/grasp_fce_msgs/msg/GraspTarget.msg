# One ranked grasp target.
uint32 cluster_id
uint32 priority                    # 1 = grasp first; unique within a GraspTargetArray
uint32 grade                       # grade by the max-membership rule (Eq 18), 1-based
float64[] membership               # evaluation vector J over the grades d1..dN
float64 score                      # scalar used for the total order (higher = earlier)
string grasp_frame_id
geometry_msgs/Point grasp_point
float64 grasp_yaw
string explanation                 # short text: which factors decided
string[] contribution_names        # categories and leaves
float64[] contributions            # their contribution to the score

# Forwarded from the cluster's ClusterFactors (same frame, same meaning): the planner's score of
# grasp_point/grasp_yaw (mm, NaN = not planned) and the alternative poses for a retry, best first.
float64 grasp_score
geometry_msgs/Point[] alternative_grasp_points
float64[] alternative_grasp_yaws
float64[] alternative_grasp_scores
# Forwarded from the cluster's ClusterFactors: cluster_id of the clusters of the same frame seen lying on
# this one (the robot's cycle.pile_order takes those first).
uint32[] lying_on_it
# Forwarded from ClusterFactors: regions without a visible stalk seen lying on this one (a count).
uint32 unpublished_lying_on_it
# Forwarded from ClusterFactors: the cluster's region in pixels in the left image (0 = unknown).
uint32 visible_area_px
