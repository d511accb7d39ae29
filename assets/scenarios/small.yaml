# A small hall for fast tests: two back-to-back rows of two racks, one pillar with extinguisher and
# bin, a striped zone with two pallets and the forklift. Lengths in metres, angles in degrees.
name: small

building:
  size: [12.0, 8.0]
  wall_height: 4.0
  wall_thickness: 0.2

spawn: {x: -4.5, y: -2.0, yaw_deg: 0.0}

racks:
  - {center: [-2.7, -0.5], count: 2, levels: 3, height: 2.0}
  - {center: [-2.7, 0.5], count: 2, levels: 3, height: 2.0}

pillars:
  - {position: [1.2, -0.5], side_deg: 0.0}

floor_lines:
  - {points: [[2.5, -3.5], [5.5, -3.5], [5.5, -1.5], [2.5, -1.5]], closed: true}

pallets:
  - {position: [3.4, -2.5]}
  - {position: [4.7, -2.5]}

forklift: {position: [3.8, 2.4], yaw_deg: 180.0}

# 4 racks x 3 levels x 3 slots = 36 slots.
boxes:
  count: 30
  variants:
    - {name: small, size: [0.40, 0.30, 0.25], share: 0.5}
    - {name: medium, size: [0.60, 0.40, 0.35], share: 0.5}

randomisation:
  box_fill: 0.75
  pose_jitter: 0.02
  yaw_jitter_deg: 5.0
