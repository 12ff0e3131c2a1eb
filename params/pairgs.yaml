# Parameters of pairgs_node (node name "pairgs"): ros2 run pairgs_ros pairgs_node --ros-args --params-file pairgs.yaml
# "/**/pairgs" applies them to a node named pairgs in any namespace (-r __ns:=/robot, a launch file's namespace).
/**/pairgs:
  ros__parameters:
    autostart: true               # configure and activate at start; false: a lifecycle manager drives the node
    # --- scene and model (read-only: given at start, read by each configure)
    scene_dir: ""                 # scene folder: point_cloud/, cameras.json or sparse/0, language_features/
    variant: "full"               # full (PairGS, contribution-weighted lifting) | fast (PairGS-Fast, centre-based)
    device: "auto"                # auto (CUDA when available) | cpu | cuda
    cache_dir: ""                 # model cache; empty: <scene_dir>/.pairgs_cache
    text_encoder: "auto"          # auto (from the scene's meta.json) | minilm | openclip[:MODEL/PRETRAINED]
    clip_checkpoint: ""           # local OpenCLIP checkpoint file; nothing is ever downloaded
    # --- everything below the model knobs can be set at run time (ros2 param set); from the next query
    # --- output frame: p_frame = scene_scale * R(scene_rotation) * p_scene + scene_translation
    frame_id: "pairgs_scene"      # tf2 places it: pairgs register prints the static_transform_publisher command
    scene_scale: 1.0
    scene_rotation: [0.0, 0.0, 0.0, 1.0]   # quaternion x, y, z, w
    scene_translation: [0.0, 0.0, 0.0]
    min_opacity: 0.0              # publish only Gaussians at least this opaque (target and background)
    publish_background: true      # ~/background: every other Gaussian
    publish_colored: false        # ~/target_colored: x, y, z + packed rgb
    publish_normals: false        # ~/target_normals: x, y, z, normal_x, normal_y, normal_z (point_step 24)
    publish_labeled: false        # ~/target_labeled: x, y, z, rgb, normals and the instance label (point_step 32)
    # --- grasp-ready target
    target_complete: true         # add the Gaussians the tree left out that belong with the selection (base, handle)
    target_min_opacity: 0.0       # drop target Gaussians less opaque than this
    target_drop_unseen: true      # drop target Gaussians no training view saw (nothing supports them)
    target_outlier_k: 0           # statistical outlier removal: neighbours (0: off)
    target_outlier_std: 2.0       # ... drop beyond mean + this many standard deviations of the neighbour distance
    target_voxel: 0.0             # voxel down-sampling, edge in frame_id units (0: off)
    target_max_points: 0          # at most this many points, deterministic uniform subsample (0: no limit)
    # --- queries
    query_mode: "auto"            # auto (plural for "red balls") | best | plural (nodes above the largest score drop)
    plural_margin: 0.05           # plural: nodes within this of the best are always selected
    min_score: -1.0               # below this best score nothing is selected; -1: always select
    relevancy: false              # LangSplat relevancy (canonical negatives) instead of cosine
    centred: true                 # score node features less the scene's mean node feature (false: as built)
    reject_absent: true           # answer nothing (match: false) when the encoder's absent-object rule says so
    # --- PairGS hyper-parameters (the paper's defaults; read-only)
    feature_level: 0              # SAM level: 0..3 = default / s / m / l
    pca_dim: 6
    k: 10
    theta_min: 0.6
    theta_max: 0.99
    levels: 10
    rho_min: 0.5
    tau_iou: 0.5
    view_check: "contribution"    # contribution | id-map (the paper's view check: ID-map pixels)
    edge_mode: "directed"         # directed | undirected | mutual (ablations)
    index_mode: "max"             # max | center (ablation: centre index only)
    use_contribution: true        # false: ω ≡ 1 (ablation)
    scale_position: true          # false: λ = 1 (ablation)
    clustering: "tree"            # tree (TreeDBSCAN) | dbscan | hdbscan (ablations)
