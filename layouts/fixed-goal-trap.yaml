name: fixed-5x12
description: The paper's maze with a fixed goal (top right) and trap (our choice; the paper's figures do not give exact cells).
start_heading: E
map: |
  ...........G
  ..#....#....
  ..#......#..
  .....#..T#..
  S...........
