image_width: 1920
image_height: 1080
camera_name: roadside_example
camera_matrix:
  rows: 3
  cols: 3
  data: [2180.5, 0.0, 957.25, 0.0, 2176.75, 545.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [2180.5, 0.0, 957.25, 0.0, 0.0, 2176.75, 545.5, 0.0, 0.0, 0.0, 1.0, 0.0]
