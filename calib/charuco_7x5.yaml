# ChArUco board: 7 x 5 squares of 0.20 m (printed area 1.40 m x 1.00 m), DICT_4X4_250 markers.
# Sized for 640x480 cameras 3-4 m away: a square spans ~20 px there. Print calib/charuco_7x5.png
# so that one square measures exactly square_m (or edit square_m to what you measure).
format_version: 1
type: charuco
squares: [7, 5]
square_m: 0.2
marker_m: 0.15
dictionary: DICT_4X4_250
