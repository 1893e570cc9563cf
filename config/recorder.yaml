# Defaults of the recorder node (vslam_weather_ros/nodes/recorder.py RecorderParams mirrors them;
# a test keeps the two equal). Command-line flags (--out, --format, ...) override these.
recorder:
  ros__parameters:
    out: ''                 # output name (required); both: NAME = native folder, NAME_bag = bag
    format: mcap            # mcap | native | both
    topics: ''              # comma-separated /topic or /topic:pkg/msg/Type; '' = player topics (+ /tf_static)
    qos: auto               # auto (adapt to publishers) | reliable | best_effort
    depth: 100              # subscription history depth
    compression: none       # MCAP chunk compression: none | zstd
    chunk_kib: 1024         # MCAP chunk size; a kill -9 loses at most the pending chunk
    flush_interval: 1.0     # s between forced chunk flushes (0 = only by size)
    png_level: 0            # native PNG zlib level 0..9 (0 keeps up live; export re-compresses)
    workers: 2              # native PNG encoder workers
    discovery_timeout: 5.0  # s to learn the type of a topic not in the defaults (and to wait, below)
    start_together: false   # subscribe only once every topic has a publisher (play_with_slam: true)
    duration: 0.0           # stop after this many s (0 = until SIGINT/SIGTERM)
    sequence_id: ''         # written into sequence.yaml and the bag's custom_data
    split_mib: 0            # start a new .mcap file of the bag past this many MiB (0 = never)
    split_duration: 0.0     # ... or past this many seconds of log time (0 = never)
    backlog_mib: 1024       # native: most MiB of messages queued for the PNG writer
