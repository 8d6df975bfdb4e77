# excaview rig file: see docs/RIG.md
machine:
  urdf: ../zx200_description/urdf/zx200.urdf
  package_dirs: [..]
  swing_joint: swing_joint
  occluder_margin_m: 0.1
dome: {ground_radius_m: 15, radius_m: 20, target_vertices: 100000}
blend: {theta_th_deg: 10}
cameras:
  - id: front
    model: ocam
    file: cameras_2048/front.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [1.95, 0.75, 2.55], rpy_deg: [-130, 0, -90]}
  - id: rear
    model: ocam
    file: cameras_2048/rear.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-3.05, 0, 2.7], rpy_deg: [-130, 0, 90]}
  - id: left
    model: ocam
    file: cameras_2048/left.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-0.5, 1.6, 3.45], rpy_deg: [-135, 0, -4.49798356639e-15]}
  - id: right
    model: ocam
    file: cameras_2048/right.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-0.5, -1.6, 3.45], rpy_deg: [-135, 0, -180]}
rgbd:
  id: arm
  link: arm_link
  arm_from_sensor: {xyz: [1, 0.45, 0.7], rpy_deg: [-25, -17, -90]}
  pinhole: {fx: 457, fy: 457, cx: 320, cy: 240, width: 640, height: 480}
  rate_hz: 15
  depth_range_m: [0.3, 10]
  mesh: {step: 2, jump_abs_m: 0.05, jump_rel_per_px: 0.01, max_joint_skew_ms: 40, keep_ms: 1000}
