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
  - {center: [-7.25, -9.0], count: 5, area: A}   # A, along the south wall
  - {center: [-7.25, -5.0], count: 5, area: B}   # B  } back to back
  - {center: [-7.25, -4.0], count: 5, area: C}   # C  }
  - {center: [-7.25, 0.0], count: 5, area: D}    # D  } back to back
  - {center: [-7.25, 1.0], count: 5, area: E}    # E  }
  - {center: [-7.25, 5.0], count: 5, area: F}    # F  } back to back
  - {center: [-7.25, 6.0], count: 5, area: G}    # G  }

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

# Scripted patrol (lt_env.policies.WaypointPatrol): east along the spawn aisle (rows C | D), north along
# the walkway east of the pillars, west down the aisle between rows E | F and back the same way.
patrol:
  - [-10.0, -2.0]
  - [2.2, -2.0]
  - [2.2, 3.0]
  - [-10.0, 3.0]
  - [2.2, 3.0]
  - [2.2, -2.0]

# Dynamic actors: the forklift loops through the open east hall and stands at its parking bay for a
# while; a worker walks up and down between the staging area and the pillars. Both stop for the robot.
actors:
  - name: forklift
    kind: forklift
    waypoints: [[13.0, 5.5], [13.0, -4.8], [9.8, -4.8], [9.8, 5.5]]
    mode: loop
    speed: 1.5
    stops: [{at: 0, wait: 8.0}, {at: 2, wait: 3.0}]
  - name: worker_0
    kind: person
    waypoints: [[6.8, -4.5], [6.8, 5.5]]
    mode: back_and_forth
    speed: 1.2
    stops: [{at: 1, wait: 4.0}]

# Semi-static changes between (and during) sessions. Session 0 is the seed's base layout.
schedule:
  description: "Thesis Fig. 4.10 on rows C and D plus random churn elsewhere"
  changes:
    # Rows C and D beside the spawn aisle: full (session 0) -> 30 % missing -> empty -> full again.
    - pattern: {name: random_missing, fraction: 0.3, select: {area: [C, D]}}
      trigger: {session: 1}
    - pattern: {name: empty, select: {area: [C, D]}}
      trigger: {session: 2}
    - pattern: {name: full, select: {area: [C, D]}}
      trigger: {session: 3}
    # Elsewhere, every session: each box goes with probability 0.05, some missing ones come back home,
    # a few move to free slots of their row's racks, two of row E swap places, and a spare replaces one of F.
    - action: remove
      select: {category: box, area: [A, B, E, F, G]}
      trigger: {every: 1, probability: 0.05}
    - action: appear
      select: {category: box, area: [A, B, E, F, G]}
      trigger: {every: 1, fraction: 0.03}
    - action: move
      select: {category: box, area: [A, B]}
      to: {free_slot: {}}
      trigger: {every: 1, fraction: 0.02}
    - action: swap
      select: {category: box, area: E}
      trigger: {every: 1, fraction: 0.04}
    - action: replace
      select: {category: box, area: F}
      with: {tags: [spare]}
      trigger: {every: 2, fraction: 0.05}
    - action: remove
      select: {category: pallet}
      trigger: {every: 1, probability: 0.15}
    - action: appear
      select: {category: pallet}
      trigger: {every: 1, fraction: 0.5}
    # During every session, 8 s after the start (postponed while a camera sees the box).
    - action: remove
      select: {category: box, area: [F, G]}
      trigger: {every: 1, start: 0, time: 8.0, fraction: 0.05}

# Light per session (TinyRenderer): daylight, then dusk and night visits; sensor ageing per session.
lighting:
  cycle: [day, day, day, dusk, day, night]
  times: [{session: 4, time: 20.0, preset: dusk}]

ageing:
  depth_noise_scale_per_session: 0.05
  rgb_noise_std_per_session: 0.3
  extrinsic_drift_deg_per_session: 0.05
  extrinsic_drift_m_per_session: 0.001
