#!/bin/sh
# Build GRBL 1.1 with grbl-sim's AVR stubs and pnpcam's simulated-time driver (for
# scripts/grbl_sim_time.py).
#   sh scripts/grbl_sim/build.sh GRBL_CHECKOUT GRBL_SIM_CHECKOUT [OUT_DIR]
# GRBL_CHECKOUT: https://github.com/gnea/grbl (1.1h, bfb67f0); GRBL_SIM_CHECKOUT:
# https://github.com/grbl/grbl-sim (9bdd165).  Their files are copied into OUT_DIR (default
# /tmp/grbl-sim-build), never into pnpcam.  Used from grbl-sim: avr/ (the registers as variables,
# the EEPROM as a file), its config.h, system_declares.c, grbl_eeprom_extensions.c and its renames
# of GRBL's main() and serial_read(); not used: its main.c, simulator.c, serial.c, platform_*.c
# and util/delay.c (a wall-clock thread), replaced by driver.c.  The one change to GRBL: its
# protocol.c copy gets "sim_poll();" as the first statement of protocol_execute_realtime(), the
# point where every wait of GRBL's main program passes (the driver runs the clock there).
set -eu
grbl="$1/grbl"
sim="$2"
out="${3:-/tmp/grbl-sim-build}"
here="$(cd "$(dirname "$0")" && pwd)"
rm -rf "$out"
mkdir -p "$out/grbl/sim"
cp "$grbl"/*.c "$grbl"/*.h "$out/grbl/"
cp -r "$sim/avr" "$sim/util" "$sim/config.h" "$sim/system_declares.c" "$sim/grbl_eeprom_extensions.c" \
  "$sim/rename_main.h" "$sim/serial_hooks.h" "$out/grbl/sim/"
cp "$here/driver.c" "$out/grbl/sim/"
# the hook: first statement of protocol_execute_realtime()
sed -i '/^void protocol_execute_realtime()/{n;s/^{$/{ extern void sim_poll(void); sim_poll();/}' "$out/grbl/protocol.c"
grep -q 'sim_poll();' "$out/grbl/protocol.c" || { echo "protocol.c: hook not inserted" >&2; exit 1; }
cd "$out/grbl/sim"
cc="gcc -fcommon -O2 -w -DF_CPU=16000000 -include config.h -I. -DPLAT_LINUX"
objs=""
for f in protocol planner settings print nuts_bolts stepper gcode spindle_control motion_control \
         limits coolant_control probe system jog report; do
  $cc -c "../$f.c" -o "$f.o"; objs="$objs $f.o"
done
$cc -include serial_hooks.h -c ../serial.c -o serial.o
$cc -include rename_main.h -c ../main.c -o grbl_main.o
for f in avr/interrupt avr/pgmspace avr/io avr/eeprom grbl_eeprom_extensions system_declares util/floatunsisf driver; do
  o="$(basename "$f").o"; $cc -c "$f.c" -o "$o"; objs="$objs $o"
done
$cc -o "$out/grblsim" $objs serial.o grbl_main.o -lm
echo "$out/grblsim"
