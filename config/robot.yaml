# Simulated 4-R(2-SS) parallel robot (Par4 / Adept Quattro family) and the sorting-line cycle.
# Validated on load (grasp_fce_robot_sim.robot.robot_config): a wrong value is refused with its name.
# Geometry: METHOD.md's illustrative sizes (R_b 0.20, L1 0.30, L2 0.53 m) scaled up so that the
# article's transfer S_BC = 1.0 m fits from anywhere on the belt area under the cameras
# (world.yaml area: |x| <= 0.40 m, |y| <= 0.26 m) to the tray beside the belt; see docs/robot.md.
/**/robot_sim_node:
  ros__parameters:
    geometry:
      base_radius: 0.30          # R_b, m: actuator axes from the base centre
      arm_length: 0.85           # L1, m
      forearm_length: 1.75       # L2, m (parallelogram rods, spherical-spherical)
      plate_half_length: 0.08    # m, tool axis to each sub-platform centre (x) at yaw 0
      plate_half_width: 0.06     # m, sub-platform centre to the attachment point (y)
      rotation_ratio: 40.0       # rad of tool yaw per m of relative sub-platform travel (pinion r = 25 mm)
      tool_offset: 0.12          # m, plate down to the tool centre point (the grip between the fingers)
      base_height: 2.00          # m, robot_base above the belt (world z)
      chain_angles_deg: [45.0, 135.0, 225.0, 315.0]
    limits:
      actuator_min_deg: -70.0    # arm angle below horizontal (negative: above)
      actuator_max_deg: 105.0
      plate_travel_max: 0.06     # m -> tool yaw limit +/- 2.4 rad
      ball_joint_max_deg: 80.0   # forearm from the plate normal
      workspace_radius: 1.35     # m, declared working cylinder (robot_base frame), all of it reachable
      workspace_z_min: -2.00     # m (belt plane)
      workspace_z_max: -1.30     # m (0.70 m above the belt)
    path:
      s_ab: 0.4                  # m, lift A -> B (article)
      s_bc: 1.0                  # m, transfer B -> C (article)
      s_cd: 0.4                  # m, lower C -> D (article)
      place_mode: offset         # offset: C = B + s_bc * place_direction | fixed: C above place_xy
      place_direction: [0.0, -1.0]
      place_xy: [0.0, -1.0]      # m, world, used by place_mode fixed
      home: [0.0, 0.0, 0.45]     # m, world: where the robot waits (out of the cameras' view of the stalks)
    motion:
      profile: poly345           # poly345 (article Eq 36) | ruckig | ruckig_blended
      a_max: 6.0                 # m/s^2 (article)
      v_max: 10.0                # m/s (ruckig profiles only)
      jerk_max: 60.0             # m/s^3, ruckig profiles; 0 = no jerk limit
      yaw_acc_max: 20.0          # rad/s^2, tool yaw
      blend_max_deviation: 0.05  # m, ruckig_blended: largest corner cut
      control_rate: 100.0        # Hz: trajectory sampling, /robot/state and /robot/joint_states
      grasp_time: 0.20           # s, closing the fingers
      release_time: 0.20         # s, T_d of Eq 37
    cycle:
      time_scale: 1.0            # 1 = real time, 0 = as fast as possible (tests)
      batches: 3                 # 0 = forever
      family: mixed              # scene family (scene_generator.FAMILIES)
      seed: 1
      n_clusters: 0              # 0 = the family's own number
      reevaluate_after_each_pick: true    # closed loop: re-image and re-rank after every pick (article, Eq 37); false: one evaluation per batch
      conveyor_transport_time: 1.0        # s, MOVING until the next batch is at the evaluation position
      resume_time: 0.5           # s, RESUMING
      target_timeout: 10.0       # s to wait for /fce/grasp_targets before the frame is published again
      evaluation_retries: 12     # frames published again (evaluator outage) before the batch is given up: ~2 min
      grasp_match_tolerance: 0.03         # m, target grasp point to the cluster's true stalk
      match_mode: nearest_stalk  # perception ids are its own: match by grasp point | id (sim-only: id = world id) | id_then_nearest
      max_attempts: 5            # grasps per cluster and batch (docs/robot.md, "Why max_attempts 5": measured 2 to 5)
      second_looks: 2            # no acceptable target left: fresh frames of the unchanged pile before resuming (docs/robot.md)
      max_picks_per_batch: 0     # per-batch budget: grasps, 0 = no limit
      max_batch_time: 0.0        # per-batch budget: s from the belt stop after which no pick starts, 0 = no limit
      retry_min_shift: 0.005     # m: a retry must move the grasp point this much from a failed one ...
      retry_min_yaw_deg: 10.0    # ... or turn the yaw this much, unless a pick has changed the pile since
      collision_retry_min_shift: 0.010   # m: after a finger collision, on the same pile, this much whatever the yaw
      retry_alternatives: true   # a retry of a failed pose takes the target's first published alternative pose
      retry_same_pose_after_change: true  # once a pick changed the pile, a failed pose may be tried again as it is
      retry_order: fresh_first   # fresh_first: clusters that have not failed in this batch first | priority
      pile_order: true           # a target goes after the targets perception sees lying on it (docs/robot.md, "Pile order")
      pile_order_unpublished: true   # with it: targets that no unpublished region (stalk hidden) lies on go first
      defer_predicted_failures: true      # targets whose planner score is below -defer_margin_miss_mm go after the frame's others
      defer_margin_miss_mm: 0.0           # 0: every pose that misses a margin (docs/robot.md, "Predicted failures")
      predicted_failure_attempts: 0       # grasps per cluster at poses the planner predicts to fail (score < -margin): 0 = none (docs/robot.md, measured 0 / 1 / 3)
      predicted_failure_margin_mm: 5.0    # mm: a pose missing a margin by more than this is a predicted failure (SGBM is ~4.4 mm low at berry tops)
      empty_grasp_radius: 0.015  # m: no grasp this close to one that closed on no stalk until a pick changes the pile (0 = off)
      pinned_retry_area_change: 0.01   # a pinned cluster whose visible area changed by no more than this share since is retried only when nothing else can go (0 = off; docs/robot.md)
    outcome:                     # grasp outcome rules (docs/robot.md); gripper sizes: config/gripper.yaml
      collision_radius_scale: 1.0         # berry bounding sphere scale in the finger sweep test
      finger_tip_margin_mm: 1.0           # fingertips close this far below the stalk's underside
      min_stalk_clearance_mm: 3.0         # stalk underside above the belt needed to get under it
      min_held_stalk_mm: 10.0             # stalk length that must lie between the fingers
      check_own_berries: true             # fingers touching the cluster's own berries: stalk too short
      pin_radius_mm: 15.0                 # upper berries this close (xy) above B pin the cluster
      pin_mass_ratio: 1.0                 # or: mass resting on it > ratio * its own mass
