# Defaults of the orbslam3 node (vslam_weather_ros/nodes/orbslam3.py Orbslam3NodeConfig mirrors
# them; test_orbslam3 keeps them equal).  With play_with_slam.launch.py:
#   slam_executable:=orbslam3 slam_name:=orbslam3 slam_odom:=/orbslam3/odom
#   slam_params:=<share>/config/orbslam3.yaml
# ORB-SLAM3 is optional (orbslam3-python, GPL-3): ./scripts/setup --with-orbslam3.
orbslam3:
  ros__parameters:
    vocabulary: ''               # DBoW2 text vocabulary (ORBvoc.txt); '' = ours (vocabulary)
    tum_path: ''                 # also write a TUM trajectory here ('' = off; must not exist)
    frame_id: map                # parent frame of /orbslam3/odom (= base_link at frame 0)
    child_frame_id: base_link
    qos: reliable                # reliable | best_effort for the image/camera_info subscriptions
    depth: 30                    # subscription history (callbacks only queue: ORB-SLAM3 runs aside)
    max_pending: 30              # unpaired images kept per camera while waiting for the other
    queue_size: 90               # pairs queued for ORB-SLAM3 (~1 MB each at 800x600); oldest dropped
    frame_timeout_s: 60.0        # a frame unanswered this long is a hang (child killed)
    log_path: ''                 # keep ORB-SLAM3's own output here ('' = a temporary file)
    loop_closing: true           # false: loopClosing: 0 (no loop closing thread, no SO3::exp aborts)
    sim3_guard: true             # skip the degenerate Sim3 samples ORB-SLAM3 1.0 aborts on (#608)
