# Stereo rig above the evaluation position of the sorting line (docs/world.md).
# A 1280 x 960 global-shutter pair (1/1.8" sensor, 3.75 um pixels, 4.16 mm
# lenses -> fx ~ 1108 px), 90 mm baseline along the belt (world x), 0.80 m above
# the belt, looking straight down. The numbers are the RECTIFIED calibration a
# stereo driver publishes with its rectified images (D = 0, R = I, common P), as
# industrial stereo heads do; the model (grasp_fce_perception.stereo_camera_model)
# also handles plumb_bob D and a rectification R for raw images.
# Field of view on the belt: 0.92 m along x, 0.69 m across (belt 0.60 m wide).
# Depth resolution at the belt: dZ = Z^2 / (fx B) * 1 px = 6.4 mm per pixel of disparity.
/**:
  ros__parameters:
    camera:
      width: 1280
      height: 960
      left:
        frame_id: stereo_left_optical
        distortion_model: plumb_bob
        d: [0.0, 0.0, 0.0, 0.0, 0.0]
        k: [1108.52, 0.0, 642.31, 0.0, 1108.52, 481.07, 0.0, 0.0, 1.0]
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        p: [1108.52, 0.0, 642.31, 0.0, 0.0, 1108.52, 481.07, 0.0, 0.0, 0.0, 1.0, 0.0]
      right:
        frame_id: stereo_right_optical
        distortion_model: plumb_bob
        d: [0.0, 0.0, 0.0, 0.0, 0.0]
        k: [1108.52, 0.0, 642.31, 0.0, 1108.52, 481.07, 0.0, 0.0, 1.0]
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        # P[0,3] = -fx * B = -1108.52 * 0.0902 m
        p: [1108.52, 0.0, 642.31, -99.988504, 0.0, 1108.52, 481.07, 0.0, 0.0, 0.0, 1.0, 0.0]
      # Camera-to-world (= robot frame axes) transform of the left optical frame:
      # x_optical = world x, y_optical = -world y, z_optical = -world z.
      world_from_left_optical:
        translation: [-0.0451, 0.0, 0.80]
        rotation_rpy: [3.141592653589793, 0.0, 0.0]
