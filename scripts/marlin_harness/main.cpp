/* Host harness around Marlin 2's unchanged src/module/planner.cpp (for scripts/marlin_time.py).

   Reads "L x y z F" (F in mm/min) and "S" (the machine stops: M400, G4) lines, hands every
   line to Planner::buffer_line as Marlin's G0/G1 does, and plays the stepper: idle() (which
   Marlin's planner calls while it waits for a free block and in synchronize()) takes the
   current block with Planner::get_current_block, times the trapezoid Marlin planned for it
   (initial_rate, accelerate_until/_before, nominal_rate, decelerate_after/_start, final_rate,
   acceleration_steps_per_s2, in steps: what stepper.cpp executes, its per-step rate updates
   taken as continuous) and releases it.  "S" calls Planner::synchronize().  Each idle() call
   that gets no block while blocks are queued (Marlin's first-move delay) is counted as the
   1 ms of the stepper's idle ISR period.

   Settings: Configuration.h's defaults (what M502 loads: steps/mm, M203, M201, M204, M205),
   then from argv: max_feed_xy_mm_s max_feed_z_mm_s (M203 X Y / Z) max_accel_xy_mm_s2
         max_accel_z_mm_s2 (M201) junction_deviation_mm (M205 J) min_segment_time_us (M205 B)
         x0 y0 z0 (the start position)
   stdout: "motion_s blocks delay_ms" */
#include "MarlinCore.h"
#include "module/planner.h"
#include "module/stepper.h"
#include "module/motion.h"
#include "module/temperature.h"
#include "gcode/parser.h"
#include <cmath>
#include <cstdio>
#include <cstdlib>

/* the symbols planner.cpp needs from the rest of Marlin; none of them is reached by XYZ moves */
xyze_pos_t current_position;
uint8_t marlin_debug_flags;
bool Stepper::abort_current_block;
void Stepper::enable_axis(const AxisEnum) {}
void Stepper::enable_extruder(E_TERN_(const uint8_t)) {}
bool Stepper::disable_extruder(E_TERN_(const uint8_t)) { return true; }
void Stepper::disable_all_steppers() {}
void Stepper::set_position(const xyze_long_t &) {}
void Stepper::set_axis_position(const AxisEnum, const int32_t &) {}
int32_t Stepper::position(const AxisEnum) { return 0; }
void Stepper::endstop_triggered(const AxisEnum) {}
int32_t Stepper::triggered_position(const AxisEnum) { return 0; }
static const block_t *running = nullptr;
bool Stepper::is_block_busy(const block_t * const b) { return b == running; }
char *GCodeParser::command_ptr, *GCodeParser::value_ptr;
uint32_t GCodeParser::codebits;
uint8_t GCodeParser::param[26];
bool GCodeParser::volumetric_enabled;
hotend_info_t Temperature::temp_hotend[HOTENDS];
hotend_watch_t Temperature::watch_hotend[HOTENDS];
#ifndef MARLIN_MAXTEMP_CONSTEXPR  /* later Marlin defines it in temperature.h (build.sh tells) */
const celsius_t Temperature::hotend_maxtemp[HOTENDS] = { 275 };
#endif
celsius_t Temperature::extrude_min_temp;
bool Temperature::allow_cold_extrude = true;
uint8_t Temperature::fan_speed[FAN_COUNT];
void serial_print_P(PGM_P) {}
void serial_echo_start() {}
void HAL_timer_enable_interrupt(const uint8_t) {}
void HAL_timer_disable_interrupt(const uint8_t) {}
bool HAL_timer_interrupt_enabled(const uint8_t) { return false; }
decltype(millis()) millis() { return 0; }  /* uint32_t, or unsigned long in later HALs */
void analogWrite(pin_t, int) {}
int map(uint16_t, uint16_t, uint16_t, uint16_t, uint16_t) { return 0; }
#ifdef MARLIN_LATER_SYMBOLS  /* what later bugfix-2.1.x planner.cpp also calls (build.sh tells) */
void SERIAL_ECHO_START() {}
template <> void SERIAL_ECHO(FSTR_P const) {}
void Stepper::set_e_position(const int32_t &) {}
/* motion.cpp get_move_distance() for three linear axes and no rotational ones (this
   configuration): the length of the XYZ displacement, |dz| for a Z-only move */
float get_move_distance(const xyze_pos_t &d OPTARG(HAS_ROTATIONAL_AXES, bool &)) {
  return std::sqrt(double(d.x) * d.x + double(d.y) * d.y + double(d.z) * d.z);
}
#endif

/* the step index where cruising / deceleration starts: planner.cpp
   calculate_trapezoid_for_block() sets accelerate_until / decelerate_after (2.1.2.5, bugfix-2.1.x
   at 3c929ab18), renamed accelerate_before / decelerate_start in later bugfix-2.1.x (the same
   values: accelerate_steps, step_event_count - decelerate_steps) */
template <class B> static auto accel_end(const B *b, int) -> decltype(double(b->accelerate_before)) { return b->accelerate_before; }
template <class B> static auto accel_end(const B *b, long) -> decltype(double(b->accelerate_until)) { return b->accelerate_until; }
template <class B> static auto decel_start(const B *b, int) -> decltype(double(b->decelerate_start)) { return b->decelerate_start; }
template <class B> static auto decel_start(const B *b, long) -> decltype(double(b->decelerate_after)) { return b->decelerate_after; }

static double total_s = 0;
static long n_blocks = 0, delay_ms = 0;

/* the time stepper.cpp takes for a block's planned trapezoid (rates in steps/s) */
static double block_time(const block_t *b) {
  const double a = b->acceleration_steps_per_s2, v0 = b->initial_rate, vf = b->final_rate,
               vn = b->nominal_rate, n = b->step_event_count;
  const double n_acc = accel_end(b, 0), n_dec = n - decel_start(b, 0);
  const double n_cru = decel_start(b, 0) - n_acc;
  double t = 0, v = v0;
  if (n_acc > 0) { const double vr = std::sqrt(v0 * v0 + 2 * a * n_acc); v = std::min(vr, vn); t += (v - v0) / a
                   + (vr > vn ? (n_acc - (vn * vn - v0 * v0) / (2 * a)) / vn : 0); }
  if (n_cru > 0) { v = vn; t += n_cru / vn; }
  if (n_dec > 0) {
    const double d = v * v - 2 * a * n_dec;  /* the rate never drops below final_rate */
    if (d >= vf * vf) t += (v - std::sqrt(d)) / a;
    else t += (v - vf) / a + (n_dec - (v * v - vf * vf) / (2 * a)) / vf;
  }
  return t;
}

void idle(bool) {
  block_t *b = planner.get_current_block();
  if (!b) { if (planner.has_blocks_queued()) delay_ms++; return; }
  running = b;
  total_s += block_time(b);
  n_blocks++;
  running = nullptr;
  planner.release_current_block();
}

int main(int argc, char **argv) {
  if (argc != 10) { std::fprintf(stderr, "usage: see main.cpp\n"); return 2; }
  const double vxy = atof(argv[1]), vz = atof(argv[2]), axy = atof(argv[3]), az = atof(argv[4]), jd = atof(argv[5]);
  planner.init();
  /* Configuration.h's defaults for every axis, E included (as M502 loads them) */
  const float steps[] = DEFAULT_AXIS_STEPS_PER_UNIT, feed[] = DEFAULT_MAX_FEEDRATE;
  const uint32_t accel[] = DEFAULT_MAX_ACCELERATION;
  constexpr int n_steps = sizeof(steps) / sizeof(steps[0]), n_feed = sizeof(feed) / sizeof(feed[0]),
                n_accel = sizeof(accel) / sizeof(accel[0]);
  LOOP_DISTINCT_AXES(i) {
    planner.settings.axis_steps_per_mm[i] = steps[std::min(int(i), n_steps - 1)];
    planner.settings.max_feedrate_mm_s[i] = feed[std::min(int(i), n_feed - 1)];
    planner.settings.max_acceleration_mm_per_s2[i] = accel[std::min(int(i), n_accel - 1)];
  }
  planner.settings.acceleration = DEFAULT_ACCELERATION;
  planner.settings.retract_acceleration = DEFAULT_RETRACT_ACCELERATION;
  planner.settings.travel_acceleration = DEFAULT_TRAVEL_ACCELERATION;
  planner.settings.min_feedrate_mm_s = feedRate_t(DEFAULT_MINIMUMFEEDRATE);
  planner.settings.min_travel_feedrate_mm_s = feedRate_t(DEFAULT_MINTRAVELFEEDRATE);
  /* the profile's limits */
  planner.settings.max_feedrate_mm_s[X_AXIS] = planner.settings.max_feedrate_mm_s[Y_AXIS] = vxy;
  planner.settings.max_feedrate_mm_s[Z_AXIS] = vz;
  planner.settings.max_acceleration_mm_per_s2[X_AXIS] = planner.settings.max_acceleration_mm_per_s2[Y_AXIS] = uint32_t(axy);
  planner.settings.max_acceleration_mm_per_s2[Z_AXIS] = uint32_t(az);
  planner.settings.min_segment_time_us = uint32_t(atol(argv[6]));
  planner.junction_deviation_mm = jd;
  planner.refresh_positioning();       /* M92: steps_to_mm, and refresh_acceleration_rates() */
  planner.refresh_acceleration_rates();
  current_position.set(atof(argv[7]), atof(argv[8]), atof(argv[9]));
  planner.set_position_mm(current_position);
  char kind[4];
  while (std::scanf("%3s", kind) == 1) {
    if (kind[0] == 'L') {
      double x, y, z, f;
      if (std::scanf("%lf %lf %lf %lf", &x, &y, &z, &f) != 4) return 2;
      xyze_pos_t dest = current_position;
      dest.x = x; dest.y = y; dest.z = z;
      planner.buffer_line(dest, f / 60.0);   /* G0/G1: F mm/min -> feedrate_mm_s */
      current_position = dest;
    }
    else planner.synchronize();
  }
  planner.synchronize();
  std::printf("%.4f %ld %ld\n", total_s, n_blocks, delay_ms);
  return 0;
}
