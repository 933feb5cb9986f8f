# Three virtual pinhole depth views of 90 degrees, 320 x 320 pixels, for consumers that
# take a pinhole depth image and its CameraInfo (nvblox, depth_image_proc, RTAB-Map):
# left (0 to 90 degrees from cam0's optical axis), front (-45 to 45) and right (-90 to 0),
# which together cover the front half-sphere the ERP grid holds. Add it beside a rig file:
#     ros2 run sphstereo_ros disparity_node --ros-args \
#       --params-file config/left_right.yaml --params-file config/views.yaml
# Each view publishes views/<name>/depth (32FC1 metres, NaN no reading; or 16UC1
# millimetres, 0 no reading), views/<name>/camera_info and views/<name>/transform
# (docs/node.md, "Depth views"); turn a view further out and its outer columns, beyond
# 90 degrees, have no reading (the ERP grid ends there).
/**:
  ros__parameters:
    views:
      names: [left, front, right]
      left:
        yaw_deg: 45.0
        fov_deg: 90.0
        width: 320
        height: 320
        encoding: 32FC1
      front:
        yaw_deg: 0.0
        fov_deg: 90.0
        width: 320
        height: 320
        encoding: 32FC1
      right:
        yaw_deg: -45.0
        fov_deg: 90.0
        width: 320
        height: 320
        encoding: 32FC1
