# Defaults of the player node (vslam_weather_ros/nodes/player.py PlayerConfig mirrors them; a
# test keeps the two equal). Pass to a launch file with `parameters=[<share>/config/player.yaml]`;
# command-line flags (--rate, --loop, ...) override these.
player:
  ros__parameters:
    seq: ''                 # sequence id under the data root (e.g. urban_fog_50)
    path: ''                # or: play this folder / bag directly
    data_root: ''           # '' = $VSLAM_WEATHER_DATA, else $XDG_DATA_HOME/vslam_weather_ros
    rate: 1.0               # speed on the recorded schedule; 0 = as fast as possible
    loop: false             # replay forever (stamps keep increasing, one lap per pass)
    start: 0.0              # skip this many recorded seconds
    duration: 0.0           # play this many recorded seconds; 0 = to the end
    clock: false            # publish /clock with each frame's stamp
    start_paused: false     # wait for ~/resume or ~/step
    qos: reliable           # reliable | best_effort (images, camera_info, odometry)
    depth: 10               # QoS history depth
    wait_for_subscribers: 0 # hold the first frame until every topic has N subscribers
    wait_for_topics: ''     # topics that must have them even if unsubscribed yet (a, b)
    restamp: false          # stamp with the time of publication
    publish_tf: true        # ground truth map -> base_link on /tf too (false if the SLAM broadcasts to base_link)
    settle_topic: ''        # after the last frame, wait until this topic (SLAM output) is quiet
    settle_quiet: 2.0       # s of quiet on settle_topic that end the wait
    settle_timeout: 60.0    # s after the last frame at most
    prefetch: 8             # frames decoded ahead
    workers: 2              # decoding threads
