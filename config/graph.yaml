# Parameters of the node graph's nodes other than the wind node (ROS 2 parameters file), read by
# `windcomp run`, `record` and `play`. A node's section in the installation file given with
# --config overrides the one here, key by key. Ports are those of a typical installation; on a
# machine without them `windcomp run` flies the built-in simulated flight through the same
# drivers over pseudo-terminals.
graph:
  ros__parameters:
    drivers: [probe, ins, aimms]   # drivers that `windcomp run` starts
    simulate_when_no_port: true    # no configured port present -> the simulated flight
    scenario: demo                 # simulated flight (windcomp simulate --help lists them)
    seed: 0
    duration_scale: 1.0
    duration_s: 0.0                # 0: the whole flight (simulation) or recording (replay)
    summary_period_s: 5.0
    in_process_inputs: true        # drivers hand records to the wind node in-process (no DDS hop),
                                   # a replay's player its payloads to the wind node and recorder;
                                   # false: the wind node subscribes to them over DDS
    replay_batch_interval_s: 0.05  # --replay --rate 0 in-process: the wind node's batches (no
                                   # latency to keep; fewer, larger computations)
probe_driver:
  ros__parameters:
    port: /dev/ttyUSB0             # $PSCAN transducer box, 100 Hz
    baud: 115200
    answer_timeout_s: 3.0
    replay: auto                   # auto: replay replay_file if the port never answers
    replay_file: ''
    capture_dir: ''                # e.g. /data/captures: every byte received, replayable
    stamping: sample_clock
    publish_temperature: true
    publish_humidity: true
ins_driver:
  ros__parameters:
    port: /dev/ttyUSB1             # VectorNav VN-200/300, $VNINS + $VNYMR at 100 Hz
    baud: 921600
    format: vectornav              # vectornav | nmea | novatel
    geoid_separation_m: 0.0        # nmea: used where a GGA has no geoid separation (0: MSL published)
    imu_source: vnymr              # vnymr (attitude + rates) | vnins (attitude only)
    rates_from_attitude: true      # a source without body rates (vnins, PASHR, INSPVA): from its attitude series
    pair_window_s: 0.004
    answer_timeout_s: 3.0
    replay: auto
    replay_file: ''
    capture_dir: ''
    stamping: sample_clock
aimms_driver:
  ros__parameters:
    port: /dev/ttyUSB2             # AIMMS-20 second serial port, 19200 8N1
    baud: 19200
    checksum: sum
    publish_humidity: false        # true when the AIMMS is the humidity source
    publish_ins: false             # true when the AIMMS is the INS (no body rates: with a lever arm no wind, NaN)
    answer_timeout_s: 3.0
    replay: auto
    replay_file: ''
    capture_dir: ''
recorder:
  ros__parameters:
    compression: zstd
    chunk_seconds: 0.5             # flush + fsync interval: a power cut loses less than 1 s
player:
  ros__parameters:
    clock: true
    clock_period_s: 0.01
    pace_window_s: 1.0
