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
    file: cameras_512/front.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [1.95, 0.75, 2.55], rpy_deg: [-130, 0, -90]}
  - id: rear
    model: ocam
    file: cameras_512/rear.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-3.05, 0, 2.7], rpy_deg: [-130, 0, 90]}
  - id: left
    model: ocam
    file: cameras_512/left.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-0.5, 1.6, 3.45], rpy_deg: [-135, 0, -4.49798356639e-15]}
  - id: right
    model: ocam
    file: cameras_512/right.txt
    max_incidence_deg: 92.5
    upper_from_cam: {xyz: [-0.5, -1.6, 3.45], rpy_deg: [-135, 0, -180]}
