# Gripper (clamping mechanism) geometry shared by perception (Eq 18'-22), the
# world's true factors and the robot's grasp outcome model. Millimetres, as in
# the article's Eq 18'-22. The article gives no numbers; these fit a two-finger
# stalk gripper for table grapes (see docs/architecture.md).
/**:
  ros__parameters:
    gripper:
      finger_width_mm: 8.0      # g
      finger_length_mm: 40.0    # l
      opening_width_mm: 24.0    # w
      finger_height_mm: 30.0    # h
