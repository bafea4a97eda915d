# Checkerboard: 9 x 6 inner corners (10 x 7 squares) of 0.10 m (printed area 1.00 m x 0.70 m).
# The whole board must be visible in an image; the black square at the corner next to corner 0
# tells the board's orientation. Print calib/checkerboard_9x6.png at one square = square_m.
format_version: 1
type: checkerboard
inner_corners: [9, 6]
square_m: 0.1
