# excaview rig file: see docs/RIG.md
dome: {ground_radius_m: 5, radius_m: 8, target_vertices: 100000}
blend: {theta_th_deg: 10}
cameras:
  - id: front
    model: opencv_fisheye
    file: ../../../tests/data/svs_real_4cam/yaml/front.yaml
    max_incidence_deg: 80
    upper_from_cam: {xyz: [2.54705899161, 0.18589541225, 0.672096279238], rpy_deg: [-100.963818619, 5.88743795721, -87.7426075227]}
  - id: back
    model: opencv_fisheye
    file: ../../../tests/data/svs_real_4cam/yaml/back.yaml
    max_incidence_deg: 80
    upper_from_cam: {xyz: [-2.03799875812, 0.0470374743946, 0.920399789353], rpy_deg: [-126.908974394, -1.4325229649, 88.0754292539]}
  - id: left
    model: opencv_fisheye
    file: ../../../tests/data/svs_real_4cam/yaml/left.yaml
    max_incidence_deg: 80
    upper_from_cam: {xyz: [0.88480246773, 1.07327923526, 1.00519617626], rpy_deg: [-138.663728009, 0.0183389225576, -2.84024849851]}
  - id: right
    model: opencv_fisheye
    file: ../../../tests/data/svs_real_4cam/yaml/right.yaml
    max_incidence_deg: 80
    upper_from_cam: {xyz: [0.803137547237, -0.983127218955, 1.00668759235], rpy_deg: [-137.503752658, -1.52421271076, 179.999885369]}
