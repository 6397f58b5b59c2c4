#!/bin/sh
# Build the host harness around Marlin 2's unchanged src/module/planner.cpp (for
# scripts/marlin_time.py).
#   sh scripts/marlin_harness/build.sh MARLIN_CHECKOUT [OUT_DIR]
# MARLIN_CHECKOUT: a checkout of https://github.com/MarlinFirmware/Marlin (2.1.x; used with
# bugfix-2.1.x at 3c929ab18 and at its 2025-10-05 state: later versions may rename what main.cpp
# calls).  Its Marlin/src and its default Configuration.h / Configuration_adv.h are copied into
# OUT_DIR (default /tmp/marlin-harness), never into pnpcam; the one change to the configuration
# is the board, BOARD_LINUX_RAMPS (renamed BOARD_SIMULATED in later bugfix-2.1.x: pins.h), whose
# HAL (src/HAL/LINUX) compiles on the host.  Every motion setting the harness needs (steps/mm,
# M203, M201, M204 T, M205 B/J) is set at run time from its arguments.
set -eu
src="$1/Marlin"
out="${2:-/tmp/marlin-harness}"
here="$(cd "$(dirname "$0")" && pwd)"
rm -rf "$out/Marlin"
mkdir -p "$out/Marlin"
cp -r "$src/src" "$out/Marlin/"
cp "$src/Configuration.h" "$src/Configuration_adv.h" "$out/Marlin/"
board=BOARD_LINUX_RAMPS
if grep -q 'BOARD_LINUX_RAMPS is now BOARD_SIMULATED' "$out/Marlin/src/pins/pins.h"; then board=BOARD_SIMULATED; fi
sed -i "s/^\([[:space:]]*#define MOTHERBOARD\) .*/\1 $board/" "$out/Marlin/Configuration.h"
grep -q "define MOTHERBOARD $board" "$out/Marlin/Configuration.h"
flags="-std=gnu++17 -O2 -D__PLAT_LINUX__ -D__MARLIN_FIRMWARE__ -Wno-expansion-to-defined -I$out/Marlin/src -I$out/Marlin/src/HAL/LINUX/include"
# later Marlin defines Temperature::hotend_maxtemp in temperature.h (constexpr); main.cpp must not
if grep -q 'static constexpr celsius_t hotend_maxtemp' "$out/Marlin/src/module/temperature.h"; then
  flags="$flags -DMARLIN_MAXTEMP_CONSTEXPR"
fi
# later planner.cpp calls motion.cpp get_move_distance() and a few serial / E-axis functions
if grep -q 'get_move_distance' "$out/Marlin/src/module/planner.cpp"; then
  flags="$flags -DMARLIN_LATER_SYMBOLS"
fi
# shellcheck disable=SC2086
g++ $flags -o "$out/marlinplan" "$here/main.cpp" "$out/Marlin/src/module/planner.cpp" -lm
echo "$out/marlinplan"
