# Robot-centric scene observation (m2diffuser_ros.scene.SceneConfig). Metres, degrees.
scene:
  label_field: label          # PointCloud2 label field (PCL PointXYZL: uint32 "label")
  max_tilt_deg: 5.0           # base pose roll/pitch beyond this is an error
  crop:                       # box in the base frame at the planning start (paper: 6 x 6 x 2 m)
    x_range: [-3.0, 3.0]
    y_range: [-3.0, 3.0]
    z_range: [0.02, 2.0]      # z minimum drops the floor points
  sampling:
    num_scene_points: 4096
    num_task_points: 512
    method: voxel_random      # voxel_random | fps
    scene_voxel_size: 0.04
    task_voxel_size: 0.01
    fps_candidates_factor: 4
  sdf:
    voxel_size: 0.04
    fill_closed_volumes: true     # enclosed free space is inside (negative)
    floor_closes_volumes: true    # the cropped floor closes boxes standing on it
    gap_closing_iterations: 1     # patch holes up to ~2 x this many voxels in scanned shells
    surface_offset: 0.0           # inflate every surface by this distance
    bounds_padding: 0.2           # only when building without a box
    obstacle_labels_grasp: [0, 1]       # scene + target object
    obstacle_labels_placement: [0, 2]   # scene + placement area (the held object is not an obstacle)
    obstacle_labels_goal: [0, 1, 2]
  floor:                      # the obstacles the base body can hit, projected onto the floor (scene/floor.py)
    enabled: true
    min_height: 0.02
    max_height: 0.40          # the base is 0.30 m tall, the arm's pedestal 0.35 m
    cell: 0.02                # a 3.5 cm leg is two cells (the 3D SDF's 4 cm voxels miss it)
