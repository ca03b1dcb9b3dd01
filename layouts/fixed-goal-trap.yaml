name: fixed-5x12
description: The paper's maze with the goal and the trap fixed, as in the study screenshots.
start_heading: E
map: |
  ...........G
  ..#....#....
  ..#......#..
  .....#..T#..
  S...........
