# Default warehouse (thesis 4.1.3, after Isaac's big_warehouse): a 30 m x 20 m hall, centred on the
# origin. Seven rows of pallet racks (five 2.7 m racks each, 4 levels, 3 box slots per level) leave
# 3 m aisles along +x; a cross aisle at x ~ 1 m, pillars with fire extinguisher and trash bin at the
# rack ends and in the open area, striped floor lines marking the walkway, a pallet zone and the
# forklift parking spot. Lengths in metres, angles in degrees.
name: warehouse

building:
  size: [30.0, 20.0]
  wall_height: 6.0
  wall_thickness: 0.3
  floor_tile: 2.0

# Robot start: middle of the aisle between rows C and D, facing +x.
spawn: {x: -10.0, y: -2.0, yaw_deg: 0.0}

racks:
  - {center: [-7.25, -9.0], count: 5}   # A, along the south wall
  - {center: [-7.25, -5.0], count: 5}   # B  } back to back
  - {center: [-7.25, -4.0], count: 5}   # C  }
  - {center: [-7.25, 0.0], count: 5}    # D  } back to back
  - {center: [-7.25, 1.0], count: 5}    # E  }
  - {center: [-7.25, 5.0], count: 5}    # F  } back to back
  - {center: [-7.25, 6.0], count: 5}    # G  }

pillars:
  - {position: [0.3, -4.5], side_deg: 0.0}
  - {position: [0.3, 0.5], side_deg: 0.0}
  - {position: [0.3, 5.5], side_deg: 0.0}
  - {position: [8.0, -3.5], side_deg: 90.0}
  - {position: [8.0, 4.0], side_deg: -90.0}

floor_lines:
  - {points: [[1.6, -9.6], [1.6, 9.6]]}                                           # walkway edge
  - {points: [[3.0, -9.4], [13.6, -9.4], [13.6, -6.0], [3.0, -6.0]], closed: true}   # pallet zone
  - {points: [[3.0, -1.8], [6.0, -1.8], [6.0, 2.8], [3.0, 2.8]], closed: true}      # staging area
  - {points: [[10.0, 6.6], [14.2, 6.6], [14.2, 8.8], [10.0, 8.8]], closed: true}    # forklift parking

pallet_size: [1.2, 0.8, 0.144]
pallets:
  - {position: [4.0, -8.5]}
  - {position: [5.5, -8.5]}
  - {position: [7.0, -8.5]}
  - {position: [8.5, -8.5]}
  - {position: [10.0, -8.5]}
  - {position: [11.5, -8.5]}
  - {position: [4.0, -6.9]}
  - {position: [5.5, -6.9]}
  - {position: [8.5, -6.9]}
  - {position: [4.5, -0.8], yaw_deg: 90.0}
  - {position: [4.5, 1.6], yaw_deg: 90.0}

forklift: {position: [12.1, 7.7], yaw_deg: 180.0}

# 35 racks x 4 levels x 3 slots = 420 slots.
boxes:
  count: 380
  variants:
    - {name: small, size: [0.40, 0.30, 0.25], share: 0.30}
    - {name: medium, size: [0.60, 0.40, 0.35], share: 0.35}
    - {name: long, size: [0.75, 0.35, 0.28], share: 0.15}
    - {name: large, size: [0.80, 0.60, 0.42], share: 0.20}

randomisation:
  box_fill: 0.85
  slot_shift: 1.0
  pose_jitter: 0.02
  yaw_jitter_deg: 5.0
  pallet_fill: 1.0
  pallet_jitter: 0.10
  pallet_yaw_jitter_deg: 5.0
