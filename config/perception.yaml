# perception_node (grasp_fce_perception): stereo images -> per-cluster factors.
# Validated on load: every value goes through the node's parameter callback (range, choice,
# consistency) and grasp_fce_perception.perception_params.load_param_file checks this file
# (unknown names are refused). Lengths are mm on the belt plane; the node turns them into
# pixels with the rig's scale, so the values hold for any resolution. The gripper geometry
# comes from config/gripper.yaml and the camera pose from config/camera.yaml (pass all three).
# Decisions and measured accuracy: docs/perception.md.
/**/perception_node:
  ros__parameters:
    sync:
      mode: exact            # exact | approximate (message_filters-style pairing)
      slop_s: 0.01           # approximate pairing: largest stamp difference, s
      queue_size: 10         # messages kept per input while waiting for partners
    tool:
      home_position: [0.0, 0.0, 0.45]   # world, m: e211 uses this until /robot/state arrives (config/robot.yaml home)
      home_yaw_rad: 0.0
    robot:
      base_height_m: 2.0     # world z of robot_base (config/robot.yaml), for tool poses given in robot_base
    segmentation:
      threshold: otsu        # otsu | local | fixed, on the S channel
      s_threshold: 40        # lower bound of the S threshold (0-255)
      hysteresis_ratio: 0.5  # coloured belt: above this share of the threshold and connected to a pixel above it (1 = off)
      hysteresis_belt_saturation: 0.5   # ... when the belt colour's HSV S (0-1) is at least this (blue 0.57; green 0.40 measured worse)
      hysteresis_unfiltered: true    # ... the weak level also read before the median filter (thin stalks over the belt)
      hysteresis_unblurred: false    # ... and before the pre-blur too (a second score pass on a coloured belt)
      min_value: 40          # darker pixels (shadows) are background
      shadow_ratio: 0.35     # coloured belt: darker than this share of the belt colour's V is shadow
      shadow_belt_saturation: 0.2   # ... on a belt whose colour's HSV S (0-1) is at least this (blue 0.57, green 0.40)
      shadow_ratio_pale: 0.45   # a paler belt that is not neutral (grey 0.08, white 0.05): the share as before
      pre_blur_sigma: 1.0    # px, on RGB before S
      median_ksize: 5
      smoothing: none        # none | coherence | bilateral (see docs/perception.md for the measured effect)
      split: watershed       # watershed | contour (article's segmentation points) | both | none (measured: docs/perception.md)
      contour_min_turn_deg: 35.0   # contour/both: least inward turn of a segmentation point
      split_saddle_ratio: 0.75
      merge_split_leftovers: true  # a split piece too small for a cluster joins its neighbour (false: belt)
      method: classical      # classical | learned (a net of cluster centres and offsets; measured: docs/perception.md, "Twenty-sixth round")
      learned_model: ""      # learned: ONNX file ("" = the package's models/region_net.onnx)
      learned_centre_threshold: 0.3   # learned: a centre-map peak above this is a cluster
      learned_centre_spacing_px: 21   # learned: peaks closer than this (net input px, a quarter of the image's) are one
      learned_min_instance_px: 30     # learned: a centre gathering fewer net input px is dropped
      learned_thin_rule: vote         # learned: a stalk touching two bodies goes whole to the one its offsets point to | grow
      learned_splits: true   # learned: the height, stalk-seed and overlying splits still cut its regions
    clusters:
      min_area_mm2: 2500.0
      max_hole_area_mm2: 60.0
      close_mm: 6.0
      split_min_distance_mm: 20.0
    stalk:
      max_width_mm: 10.0
      min_length_mm: 8.0
      branch_offset_mm: 8.0
      require: true
      min_darkening: 20.0    # Lab L: stalk candidates darker than the berries by this (drops berry slivers); 0 = off
      min_chroma: 0.02       # ... or of another (r, g) chromaticity than the berries (shadowed clusters); 0 = off
      short_reach_mm: 20.0   # a candidate reaching less than this from the body passes by colour alone ...
      short_min_chroma: 0.0  # ... differing by this (short dark gaps between berries are of their colour); 0 = off (0.015: fewer false detections, the line sorts less)
      max_foot_dive_mm: 45.0   # a candidate whose foot lies this far below the body beside it dives under it (a stalk of a cluster beneath): not taken; 0 = off
      foot_dive_fallback: true   # a region whose every candidate dives takes the longest (the line sorts 37 more of 52 runs' 1,756, damages 9 more; false: fewer false detections)
      node_arms_reach_body: true   # a split whose arm ends free (away from the body, not heading for it, touching no other region) is a crossing stalk, not a node
      require_holdable_length: false  # true: a seen stalk shorter than grasp_planner.min_held_stalk_mm is seen, not graspable (fewer false detections, the line sorts less)
      tip_touch_mm: 3.0      # a candidate whose far end touches another region is a cut stalk / sliver; 0 = off (with the fallback the line sorts 25 more of 2,638 over 76 runs)
      tip_touch_fallback: true   # with the rule: still taken when no stalk over berries reaches that region
      overlying: true        # stalks lying over other clusters' berries, given to the stalk-less region at their foot
      overlying_min_length_mm: 36.0   # ... a straight run at least this long
      overlying_min_rise_mm: 4.5      # ... this far above the berries beside it by stereo (a rachis lies below them)
      overlying_split: true           # ... whose foot enters a region with a stalk: cut it between the two feet
      overlying_own_region_min_rise_mm: 20.0   # ... or lying over the region its foot enters, this high (0 = never)
      split_regions: true    # k visible stalks -> k clusters (the line sorts more with it, docs/perception.md)
      split_method: seeded   # seeded (stalk seeds grow geodesically around height jumps) | nearest_foot
      seed_depth_mm: 30.0    # seeded: the seed runs this far past the stalk foot into the cluster
      same_node_mm: 20.0     # seeded: two stalk candidates whose free ends are closer are one node's arms (0 = off)
    berries:
      min_diameter_mm: 12.0
      max_diameter_mm: 32.0
      mean_weight_g: 7.5     # k_a of Eq 26
    stereo:
      max_height_mm: 450.0   # stereo search range; stacked piles reach 320 mm (docs/perception.md)
      stalk_max_above_surface_mm: 25.0   # a stalk end this far above the surface round it is a mismatch (0 = off)
      patch_radius_px: 7
      samples: 9
      samples_on_stalk: true # each sample on the stalk pixel nearest the chord B-A (a bent stalk); false: on the chord
      pad_left_edge: true    # SGBM's unmatched left band (~310 px) falls on padding, not on a pile near the left edge
      height_map_range: full       # SGBM from the belt up to max_height_mm | adaptive: to the pile's top + margin (faster)
      height_map_margin_mm: 40.0   # adaptive: searched this far above the top a half-resolution pass finds
    pile_order:
      min_step_mm: 5.0       # higher by this along a shared border = lies on it (ClusterFactors.lying_on_it; 0 = off)
      band_mm: 3.0           # the border: each region's pixels this close to the other
      region_step_mm: 0.0    # or higher on the border and the whole region this much higher (median; 0 = off)
      shoulder_rise_mm: 40.0  # the seen surface round the stalk foot this much above it = one more unseen cluster on it (0 = off)
      shoulder_radius_mm: 25.0  # ... within this of the foot (mm on the belt)
      stalk_over_share: 0.0   # a cluster whose stalk lies over another at this share of its chord lies on it (0 = off)
      stalk_over_min_height_mm: 10.0   # ... counting the chord where the stalk stands this high above the belt
    factors:
      centroid_weights: grey # f(x, y) of Eq 25: grey | saturation | uniform
      freshness_statistic: mean     # Eq 27: mean (article) | lit (see docs/perception.md)
      occlusion_line: cluster_axis  # Eq 23 halves: stalk (article's fitted stalk line) | cluster_axis (B -> centroid)
      occlusion_estimate: stereo    # e24: stereo (outline under a higher neighbour) | halves (the article's Eq 23)
      occlusion_ring_mm: 6.0        # stereo e24: ring just outside the cluster that is inspected
      occlusion_step_mm: 15.0       # stereo e24: a neighbour this much higher there lies on the cluster
    belt:                    # belt appearance for segmentation (docs/perception.md, "Any belt")
      model: auto            # auto: learned (service ~/learn_belt) > colour_srgb > the frame's dominant colour | neutral (plain S)
      colour_srgb: [0.0, 0.0, 0.0]   # a known belt colour (sRGB 0-255); 0, 0, 0 = not given
      min_share: 0.3         # auto, nothing learned: the dominant colour is the belt when it covers this share
      learn_frames: 5        # stereo sets of the empty belt ~/learn_belt averages
    output:
      grasp_frame_id: world
      publish_debug_image: true
    watchdog:
      no_image_warn_s: 5.0
    grasp_planner:           # the published grasp pose (docs/perception.md, "Grasp-pose planner")
      method: planner        # planner (margins along the seen stalk) | midpoint (the article's A-B / E-B midpoint)
      fallback: best         # no pose keeps every margin: best (least bad pose) | midpoint
      candidates_along_stalk: 17
      yaw_offsets_deg: [-30.0, -15.0, 0.0, 15.0, 30.0]   # added to the local stalk heading
      min_held_stalk_mm: 10.0       # the robot's outcome.* thresholds (config/robot.yaml)
      min_stalk_clearance_mm: 3.0
      finger_tip_margin_mm: 1.0
      collision_radius_scale: 1.0
      check_own_berries: true
      stalk_radius_mm: 2.1   # not measured by stereo; the world draws 1.6-2.6
      held_safety_mm: 3.0    # acceptable pose: every margin exceeds its threshold by these
      berry_safety_mm: 2.0
      belt_safety_mm: 1.0
      weight_held: 1.0       # score = min over margins of weight * min(excess, margin_cap_mm)
      weight_own_berries: 1.0
      weight_neighbour_berries: 1.0
      weight_belt: 1.0
      margin_cap_mm: 10.0
      sample_spacing_mm: 1.0
      alternatives: 3               # retry poses published per cluster (docs/robot.md, "Retries"); 0 = none
      alternative_min_shift_mm: 6.0 # each differs from the chosen pose and the earlier ones by more than this...
      alternative_min_yaw_deg: 11.0 # ... or by more than this in yaw (above the robot's 5 mm / 10 deg retry rule)
      alternative_scope: any        # any (score order, acceptable poses first) | acceptable (margins kept only)
      obstacle_model: height_map    # fingers clear: regions (berry fits, outlines) | height_map (+ stereo under the jaw)
      surface_spacing_mm: 3.0       # grid of the height-map points
      surface_stalk_band_mm: 4.0    # height-map points this close to the planned stalk are the stalk itself
      surface_min_height_mm: 5.0    # lower ones are the belt
      stalk_polyline_mm: 3.0        # the seen stalk follows its pixels (a point every 3 mm; 0 = the line A-B)
      surface_own_region: true      # the own region's height-map points join its fitted berries
