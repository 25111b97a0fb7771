# bevheight calibration file: intrinsics and the camera pose in the road frame.
# Road frame: x forward, y left, z up, z = 0 the reference plane. Pose angles in degrees,
# R = Rz(yaw)·Ry(pitch)·Rx(roll) on the camera body frame; positive pitch looks down.
camera_name: roadside_example
image_width: 1920
image_height: 1080
camera_matrix: [2180.5, 0.0, 957.25,
                0.0, 2176.75, 545.5,
                0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients: [0.0, 0.0, 0.0, 0.0, 0.0]
camera_to_road:
  pose: {x: 0.35, y: -0.42, z: 6.1, roll_deg: 1.3, pitch_deg: 12.0, yaw_deg: 2.0}
