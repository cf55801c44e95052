# The helper's node (node 2) dies 5 s into the run; the ego and the world go on.
faults:
  kill:
    - {node: 2, at_s: 5.0}
