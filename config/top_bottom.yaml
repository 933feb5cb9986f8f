# sphstereo_ros parameters for a top_bottom rig: two forward-looking 195 degree
# equidistant (Kannala-Brandt) fisheyes, 1024 x 1024 pixels, cam1 0.25 m below cam0 (+y of cam0's optical frame).
# Replace the calibration with your own (see README, "Bring your own rig");
# conventions in docs/conventions.md: T_cam1_cam0 maps cam0 points to cam1, X1 = R X0 + t.
# Speed: the flow settings below are the real-time profile: DIS stops at half resolution
# and the consistency check's backward flow one level coarser still (13-17 disparity
# images per second at this ERP size on two CPU cores, docs/benchmarks.md). For the
# accuracy-first profile (about 6 per second there, MAE 0.61 instead of 0.67 px on the
# standard benchmark, docs/accuracy.md) delete the flow section, or run with
#     -p flow.dis.finest_scale:=0 -p flow.dis.backward_finest_scale:=0
# "/**" applies to the node under any name and in any namespace (-r __node:=stereo_front,
# -r __ns:=/rig).
/**:
  ros__parameters:
    rig:
      orientation: top_bottom
      rotation: [1.0, 0.0, 0.0,
                 0.0, 1.0, 0.0,
                 0.0, 0.0, 1.0]
      translation: [0.0, -0.25, 0.0]
    cam0:
      model: equidistant
      width: 1024
      height: 1024
      intrinsics: [296.0, 296.0, 511.5, 511.5]
      distortion: [0.012, -0.004, 0.0008, -0.0001]
      fov_deg: 195.0
    cam1:
      model: equidistant
      width: 1024
      height: 1024
      intrinsics: [296.0, 296.0, 511.5, 511.5]
      distortion: [0.012, -0.004, 0.0008, -0.0001]
      fov_deg: 195.0
    erp:
      width: 640
      height: 640
      alpha_range_deg: [-90.0, 90.0]
      beta_range_deg: [-90.0, 90.0]
    depth:
      # Closer than this, a pixel is refused (no range, no point): about twice the
      # baseline, where the ERP disparity reaches 30 degrees. It also sets
      # DisparityImage.max_disparity (about 107 px on this 640-pixel grid); 0 = no limit.
      min_range_m: 0.5
      # Farther than this, no range and no point (the disparity stays): at 20 m the
      # disparity is 2.5 px here, and a tenth of a pixel is 4 % of the range.
      max_range_m: 20.0
    flow:
      dis:
        finest_scale: 1
        backward_finest_scale: 2
