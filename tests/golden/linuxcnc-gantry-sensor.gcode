(pnpcam 0.5.0 for machine linuxcnc-gantry-sensor [LinuxCNC 2.9])
(tiny test job)
(moves 2, paper cost 13, lower bound 13)
(estimated machine time 13.0 s [planner model stop], lower bound 5.3 s)
G21
G90
G94
G17
G40
G49
G61
G10 L2 P1 X-950 Y-750 Z-320
G54
M65 P0
G0 Z250
(move 1/2 pick [2, 0, 0] place [1, 0, 1])
G0 X75 Y55 Z250
G0 X75 Y55 Z15
G1 X75 Y55 Z10 F900
M64 P0
M66 P0 L3 Q2
o1 if [#5399 LT 0]
(abort, vacuum not confirmed at move 1: the part was not picked)
o1 endif
G4 P0.25
G1 X75 Y55 Z15 F900
G0 X75 Y55 Z25
G0 X66 Y55 Z35
G0 X65 Y55 Z35
G0 X65 Y55 Z25
G1 X65 Y55 Z20 F900
M65 P0
G4 P0.15
G1 X65 Y55 Z25 F900
(move 2/2 pick [2, 1, 0] place [0, 0, 2])
G0 X66 Y56 Z25
G0 X75 Y65 Z20
G0 X75 Y65 Z15
G1 X75 Y65 Z10 F900
M64 P0
M66 P0 L3 Q2
o2 if [#5399 LT 0]
(abort, vacuum not confirmed at move 2: the part was not picked)
o2 endif
G4 P0.25
G1 X75 Y65 Z15 F900
G0 X75 Y65 Z35
G0 X55 Y55 Z35
G1 X55 Y55 Z30 F900
M65 P0
G4 P0.15
G1 X55 Y55 Z35 F900
(end of job)
M2
