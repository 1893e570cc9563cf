# Defaults of the sim node (vslam_weather_ros/nodes/sim.py SimNodeConfig mirrors them; a test
# keeps the two equal). Pass to a launch file with `parameters=[<share>/config/sim.yaml]`.
# Weather parameters (rain, road_wetness, snow, road_snow, leaves, road_leaves, dust, fog; 0..1)
# default to the seq id's weather; set them to override it, also at run time
# (`ros2 param set /sim fog 0.75`; road_* only at start-up).
sim:
  ros__parameters:
    seq: urban_default        # catalog id: world + weather ('' or none = world + weather params)
    world: ''                 # urban | terrain with seq none ('' = urban); else '' or seq's world
    seed: 0                   # world seed (all weathers of a world share it)
    width: 800                # image size; intrinsics scale with it (fx = width / 2)
    height: 600
    rate_hz: 30.0             # captures per second of simulated time
    realtime: true            # pace to the wall clock; false = as fast as possible + /clock
    clock: false              # publish /clock also in real time
    loop: false               # drive the route again at its end (stamps keep increasing)
    max_frames: 0             # stop after N frames; 0 = the whole route
    epoch_ns: 1700000000000000000  # stamp of frame 0
    qos: reliable             # reliable | best_effort (images, camera_info, odometry)
    depth: 10                 # QoS history depth
    wait_for_subscribers: 0   # hold the first frame until an image topic has N subscribers
    publish_tf: true          # ground truth map -> base_link on /tf too (false if the SLAM broadcasts to base_link)
    camera_processes: auto    # true / false: the two cameras in two processes (one per core) or here; auto: processes on 2+ CPUs
