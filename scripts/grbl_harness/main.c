/* Reads "L x y z F" (F mm/min, -1 = rapid) and "S" (the machine stops: vacuum switch, dwell)
   lines; plans each line in GRBL's own planner as it arrives (plan_buffer_line +
   planner_recalculate), executes the planned blocks as constant-acceleration trapezoids from
   their planned entry speeds (what stepper.c runs), and prints the total motion time in seconds
   and the number of blocks.  GRBL's planner is a ring of BLOCK_BUFFER_SIZE (16) slots holding
   at most 15 blocks (plan_check_full_buffer()); lines arrive faster than the machine moves (a
   streamed program), so a line that finds the ring full waits, as mc_line() does, until the
   stepper has taken the oldest block (st_prep_buffer() discards it when its last segment is
   prepared): that block runs with the exit speed planned so far, the next block's entry speed,
   which plan_discard_current_block() / block_buffer_planned then keep fixed.  "S" (a full stop:
   M8/M9, G4) runs every block left. */
#include "grbl.h"
#include <stdio.h>
settings_t settings;
system_t sys;
int32_t sys_position[N_AXIS];
volatile uint8_t sys_rt_exec_state;
void st_update_plan_block_parameters(void) {}
void protocol_execute_realtime(void) {}
uint8_t get_direction_pin_mask(uint8_t axis_idx) { return (uint8_t)(1 << axis_idx); }

static double block_time(plan_block_t *b, double exit_sqr) {
  double a = b->acceleration;               /* mm/min^2 */
  double vn = plan_compute_profile_nominal_speed(b);
  double v0s = b->entry_speed_sqr, v1s = exit_sqr, L = b->millimeters;
  double da = (vn*vn - v0s)/(2*a), dd = (vn*vn - v1s)/(2*a);
  double t;
  if (da + dd <= L) t = (vn - sqrt(v0s))/a + (vn - sqrt(v1s))/a + (L - da - dd)/vn;
  else { double vp = sqrt((2*a*L + v0s + v1s)/2); t = (vp - sqrt(v0s))/a + (vp - sqrt(v1s))/a; }
  return t*60.0; /* min -> s */
}

/* the stepper takes the oldest planned block and runs it to its end; its time in s */
static double run_oldest(void) {
  plan_block_t *b = plan_get_current_block();
  if (b == NULL) return 0.0;
  plan_discard_current_block();
  plan_block_t *next = plan_get_current_block();
  return block_time(b, next ? next->entry_speed_sqr : 0.0);
}

int main(int argc, char **argv) {
  double vx = atof(argv[1]), vz = atof(argv[2]), ax = atof(argv[3]), az = atof(argv[4]), jd = atof(argv[5]);
  for (int i = 0; i < N_AXIS; i++) settings.steps_per_mm[i] = 800.0;
  settings.max_rate[0] = settings.max_rate[1] = vx*60; settings.max_rate[2] = vz*60;
  settings.acceleration[0] = settings.acceleration[1] = ax*3600; settings.acceleration[2] = az*3600;
  settings.junction_deviation = jd;
  sys.f_override = sys.r_override = 100;
  plan_reset();
  char kind[4]; double total = 0; float target[N_AXIS]; double f;
  plan_line_data_t pl;
  int n = 0;
  while (scanf("%3s", kind) == 1) {
    if (kind[0] == 'L') {
      if (scanf("%f %f %f %lf", &target[0], &target[1], &target[2], &f) != 4) return 2;
      memset(&pl, 0, sizeof(pl));
      if (f < 0) { pl.condition = PL_COND_FLAG_RAPID_MOTION; pl.feed_rate = SOME_LARGE_VALUE; } else pl.feed_rate = f;
      while (plan_check_full_buffer()) total += run_oldest();  /* mc_line() waits for a slot */
      if (plan_buffer_line(target, &pl) == PLAN_OK) n++;
    } else {  /* stop: execute every planned block */
      while (plan_get_current_block() != NULL) total += run_oldest();
      /* the position stays where the last block ended (pl.position in the planner) */
    }
  }
  printf("%.4f %d\n", total, n);
  return 0;
}
