# bevheight node, a 4-camera intersection sharing one loaded model. Each camera has its own
# topics (`<cam>/image`, `<cam>/image/compressed`, `<cam>/camera_info`, `<cam>/detections`,
# `<cam>/markers`, …), calibration, pose parameters (`<cam>.camera.pose.*`) and lift tables.
# The embedded model runs on a fresh clone; for the official weights see bevheight.param.yaml
# (`bevheight import CKPT --model bevheight_r50_dair_102_128x128 -o models/bevheight_r50_dair.bpk`).
/**:
  ros__parameters:
    model:
      preset: bevheight_synth_tiny_640
      weights: models/bevheight_synth_tiny_640.bpk   # your site's weights
    road_frame: road
    score_threshold: 0.3
    image_transport: compressed   # the intersection's cameras send JPEG (image/compressed)
    cameras: [north, east, south, west]
    north:
      camera_frame: north_camera_optical
      calibration: {file: calib/roadside_example.yaml}  # this camera's own file
    east:
      camera_frame: east_camera_optical
      calibration: {file: calib/roadside_example.yaml}  # this camera's own file
    south:
      camera_frame: south_camera_optical
      calibration: {file: calib/roadside_example.yaml}  # this camera's own file
    west:
      camera_frame: west_camera_optical
      calibration: {file: calib/roadside_example.yaml}  # this camera's own file
