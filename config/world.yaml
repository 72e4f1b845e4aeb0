# Simulated world of the sorting line (grasp_fce_robot_sim.world.scene_generator, docs/world.md).
# Lengths in metres unless the key says _mm; families override the scene-family
# ranges (see FAMILIES in scene_generator.py for every key and its default).
/**:
  ros__parameters:
    world:
      area_x: [-0.37, 0.37]          # belt area both cameras see (config/camera.yaml), m
      area_y: [-0.25, 0.25]
      belt_half_width: 0.30          # m; brushed-steel side guards beyond
      belt_colour: grey              # grey | green | blue | white (world.shading.BELT_COLOURS)
      berry_colour_srgb: [205.0, 208.0, 128.0]   # White Rosa yellow-green
      berry_colour_jitter: 0.06      # per-cluster colour spread (relative)
      drape_slope: 0.55              # how steeply a cluster drapes over one below it (m/m)
      contact_radius_scale: 0.92     # soft berries: contact spheres a little smaller
      max_stack_level: 3             # at most three layers (level = 1 + the highest level a cluster rests on)
      camera_height: 0.80            # m, cameras above the belt (config/camera.yaml): settled clusters stay in view
      families:
        mixed:
          n_clusters: [2, 12]
          berries: [20, 120]
