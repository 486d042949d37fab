# paths must exist for the loader to go on: /dev/null stands for a recording
defaults:
  topics: {camera: /camera/image_raw, imu: /imu, joints: /joint_states}
recordings:
  - file: /dev/null
    terrain: grass
    gait: {step_height: 0.12, hip_splay: 0.09}
  - file: /dev/null
    terrain: sand
    gait: {step_height: 0.03, hip_splay: 0.17}
    time_range: [5, 65]
    split: test
    gait_cost: false
  - file: /dev/null
    terrain: pebbles
    topics: {gait: /gait_parameters}
