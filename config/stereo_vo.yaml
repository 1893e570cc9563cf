# Defaults of the stereo_vo node (vslam_weather_ros/nodes/stereo_vo.py VoNodeConfig and
# vslam_weather_ros/vo/stereo_vo.py StereoVoConfig mirror them; test_stereo_vo_node keeps them
# equal). Launch files pass this file with `parameters=[<share>/config/stereo_vo.yaml]`.
stereo_vo:
  ros__parameters:
    # node
    tum_path: ''                 # also write a TUM trajectory here ('' = off; must not exist)
    frame_id: map                # parent frame of /vo/odom (= base_link at the first frame)
    child_frame_id: base_link
    qos: reliable                # reliable | best_effort for the image/camera_info subscriptions
    depth: 30                    # subscription history: frames buffered while the VO is busy
    max_pending: 30              # unpaired images kept per camera while waiting for the other
    # features and stereo matching
    max_features: 1500           # Shi-Tomasi corners per keyframe
    quality_level: 0.001
    min_distance_px: 5
    klt_window_px: 21
    klt_levels: 3
    max_row_error_px: 1.0        # rectified pair: a stereo match must stay on its row
    min_disparity_px: 0.5
    max_depth_m: 120.0
    fb_max_error_px: 1.0         # forward-backward KLT check
    # pose
    ransac_reprojection_px: 1.5
    ransac_iterations: 200
    min_inliers: 12              # fewer PnP inliers = tracking lost (no pose for that frame)
    keyframe_min_inliers: 150    # new keyframe below this many inliers...
    keyframe_min_track_ratio: 0.5  # ...or when half the keyframe's tracks are gone
    max_step_m: 5.0              # a jump larger than this between frames counts as lost
