format_version: 1
type: charuco
squares: [7, 5]
square_m: 0.2
marker_m: 0.15
dictionary: DICT_4X4_250
