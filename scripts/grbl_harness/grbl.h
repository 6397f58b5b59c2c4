/* host stub of grbl.h: just what planner.c and nuts_bolts.c need (measurement harness only) */
#ifndef grbl_h
#define grbl_h
#include <stdint.h>
#include <string.h>
#include <math.h>
#include <stdlib.h>
#include <stdbool.h>
#include <inttypes.h>
#define MINIMUM_JUNCTION_SPEED 0.0
#define MINIMUM_FEED_RATE 1.0
#define _delay_ms(x)
#define _delay_us(x)
#include "nuts_bolts.h"
#include "planner.h"
typedef struct { float steps_per_mm[N_AXIS]; float max_rate[N_AXIS]; float acceleration[N_AXIS]; float junction_deviation; } settings_t;
extern settings_t settings;
typedef struct { uint8_t abort; uint8_t state; uint8_t f_override; uint8_t r_override; } system_t;
extern system_t sys;
extern int32_t sys_position[N_AXIS];
extern volatile uint8_t sys_rt_exec_state;
void st_update_plan_block_parameters(void);
void protocol_execute_realtime(void);
uint8_t get_direction_pin_mask(uint8_t axis_idx);
#endif
