# bevheight node, one roadside camera. Load with
#   bevheight node --params-file config/bevheight.param.yaml
# or   ros2 run … --ros-args --params-file config/bevheight.param.yaml
# Every parameter is listed in `src/ros/config.rs`; only camera.pose.* may change at run time.
#
# The model below is the one embedded in the repository (trained here on synthetic scenes), so
# this file runs on a fresh clone. For the official weights, import the checkpoint once:
#   bevheight import bevheight_r50_864_1536.ckpt --model bevheight_r50_dair_102_128x128 \
#       -o models/bevheight_r50_dair.bpk
# then set `preset: bevheight_r50_dair_102_128x128` and `weights: models/bevheight_r50_dair.bpk`
# (a package loads only into the preset it records, so change both).
/**:
  ros__parameters:
    model:
      preset: bevheight_synth_tiny_640           # shipped name or a preset YAML path
      weights: models/bevheight_synth_tiny_640.bpk  # .bpk package, official .safetensors or .ckpt
      backend: flex                            # flex (CPU); wgpu / cuda when built with them
      test_views: []   # extra passes per frame, averaged: e.g. [flip, "shift=0,-8", "flip+shift=0,-8"] (one network pass each)
    road_frame: road              # boxes are published in this frame; TF lookups road ← camera
    camera_frame: ""              # camera optical frame; empty = the image header's frame_id
    score_threshold: 0.3
    diagnostics_period_s: 1.0
    max_frame_age_s: 0.0          # > 0: drop frames older than this when inference is free
    calibration_sync_timeout_s: 0.2  # a frame waits this long for the camera_info / TF of its stamp
    image_reliability: best_effort  # best_effort matches every publisher; reliable only reliable ones
                                    # (set reliable for raw 1080p Image from a reliable publisher:
                                    # a best-effort reader loses most 6 MB frames)
    image_transport: raw          # raw (image), compressed (image/compressed) or both
    use_sim_time: false           # true: run on /clock (a replayed bag's time line)
    health:
      min_rate_hz: 0.0            # expected camera rate bounds (0 = none); WARN outside ±10 %
      max_rate_hz: 0.0
      stall_periods: 10.0         # ERROR when frames arrive but nothing is published this long
    calibration:
      file: calib/roadside_example.yaml   # start-up calibration (any calib/ format); "" = none
      precedence:
        intrinsics: [camera_info, file]
        extrinsics: [parameters, tf, file]
    # A start-up camera pose (all six or none; metres and degrees, positive pitch looks down).
    # Leave it out to take the pose from TF or the calibration file; set single values at run
    # time with `ros2 param set /bevheight camera.pose.pitch 12.5`.
    # camera:
    #   pose: {x: 0.35, y: -0.42, z: 6.1, roll: 1.3, pitch: 12.0, yaw: 2.0}
