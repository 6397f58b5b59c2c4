(pnpcam 0.5.0 for machine grbl-gantry-paper [GRBL 1.1])
(tiny test job)
(moves 2, paper cost 13, lower bound 13)
(estimated machine time 65.5 s [planner model junction_deviation], lower bound 5.7 s)
G21
G90
G94
G17
G54
M9
G0 Z240
(move 1/2 pick [2, 0, 0] place [1, 0, 1])
G0 X65 Z240
G0 X65 Y45 Z240
G0 X65 Y45 Z14
G1 X65 Y45 Z10 F600
M8
G4 P0.3
G1 X65 Y45 Z14 F600
G0 X65 Y45 Z240
G0 X55 Y45 Z240
G0 X55 Y45 Z24
G1 X55 Y45 Z20 F600
M9
G4 P0.2
G1 X55 Y45 Z24 F600
G0 X55 Y45 Z240
(move 2/2 pick [2, 1, 0] place [0, 0, 2])
G0 X65 Y45 Z240
G0 X65 Y55 Z240
G0 X65 Y55 Z14
G1 X65 Y55 Z10 F600
M8
G4 P0.3
G1 X65 Y55 Z14 F600
G0 X65 Y55 Z240
G0 X45 Y55 Z240
G0 X45 Y45 Z240
G0 X45 Y45 Z34
G1 X45 Y45 Z30 F600
M9
G4 P0.2
G1 X45 Y45 Z34 F600
G0 X45 Y45 Z240
(end of job)
M2
