# Every action and trigger kind on the boxes of a warehouse. Assumes boxes of category "box" on racks
# 1 and 2 with levels 0 and 1, area "A", and spare boxes tagged "spare" (hidden until used).
description: "All change kinds: remove, appear, move, swap, replace, per-rack pattern, timed and random"
spares: {tags: [spare]}
changes:
  # Before session 1: 30 % of rack 1's boxes are missing.
  - pattern: {name: random_missing, fraction: 0.3, select: {rack: 1}}
    trigger: {session: 1}
  # Every other session, each box on the lower two levels of rack 2 goes with probability 0.1 ...
  - action: remove
    select: {category: box, rack: 2, level: [0, 1]}
    trigger: {every: 2, probability: 0.1}
  # ... and in the sessions between, missing boxes come back home (as many as a quarter of all boxes).
  - action: appear
    select: {category: box}
    trigger: {every: 2, start: 3, fraction: 0.25}
  # Session 2, 12.5 s into the episode (applied only while no camera sees the box): 10 % of area A's
  # boxes move to free slots on rack 2.
  - action: move
    select: {category: box, area: "A"}
    to: {free_slot: {rack: 2}}
    trigger: {session: 2, time: 12.5, fraction: 0.1}
  # Sessions 2 and 4: two boxes of rack 1 exchange their places.
  - action: swap
    select: {category: box, rack: 1}
    trigger: {sessions: [2, 4], fraction: 0.2}
  # Session 3: one box of rack 2 is replaced by a spare of another variant.
  - action: replace
    select: {category: box, rack: 2}
    with: {tags: [spare]}
    trigger: {session: 3, fraction: 0.1}
  # Session 5: everything back to full shelves.
  - pattern: {name: full, select: {category: box}}
    trigger: {session: 5}
