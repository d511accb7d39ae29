# The three shelf states of the thesis's Fig. 4.10, one per session:
# session 0 full shelves, session 1 shelves with 30 % of the boxes missing at random, session 2 empty.
# Later sessions keep the empty shelves (a schedule only lists changes).
description: "Thesis Fig. 4.10: full -> random boxes missing -> empty"
changes:
  - pattern: {name: full, select: {category: box}}
    trigger: {session: 0}
  - pattern: {name: random_missing, fraction: 0.3, select: {category: box}}
    trigger: {session: 1}
  - pattern: {name: empty, select: {category: box}}
    trigger: {session: 2}
