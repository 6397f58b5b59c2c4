/* pnpcam's driver for GRBL 1.1 built with grbl-sim's AVR stubs (measurement harness only).

   grbl-sim (https://github.com/grbl/grbl-sim) compiles GRBL's own sources for the host and
   replaces the AVR registers by variables (its avr/ folder).  Its own main.c/simulator.c run the
   firmware in a second thread against a simulated 16 MHz clock that follows the wall clock, and
   its _delay_ms() sleeps in real time; this file replaces those three parts (and its serial and
   platform files) so that one program runs in simulated time only, the same every run:

   - The main program (GRBL's protocol_main_loop, parser, planner, segment preparation) takes no
     time.  Simulated time passes only when it waits: each protocol_execute_realtime() call (the
     one line added to GRBL's protocol.c by build.sh) first runs the clock to the next hardware
     event, and GRBL's _delay_ms()/_delay_us() busy waits run it by their length.
   - Hardware events, in CPU cycles of a 16 MHz ATmega328p: the step timer (Timer1 in CTC mode:
     one TIMER1_COMPA interrupt every (OCR1A + 1) x prescaler cycles while OCIE1A is set, as
     stepper.c programs it), and the serial port: one byte each way every 10 bit times of the baud
     rate GRBL sets (UBRR0, U2X0), the RX interrupt on each received byte, the UDRE interrupt
     (GRBL's serial.c) when a byte has left.
   - The host is a character-counting streamer (GRBL's documented streaming protocol): it sends
     the next line as soon as the bytes of the lines not yet answered ('ok' or 'error') plus this
     one fit in RX_WINDOW bytes (127: GRBL 1.1's serial ring holds 128), and reads each answer the
     moment its last byte has arrived.

   usage: grblsim [-w RX_WINDOW] [-l LINE_TIMES_FILE] PRELUDE PROGRAM
   PRELUDE: lines sent first, untimed (settings, G10 L20); PROGRAM: the timed lines (comments and
   blank lines already removed).  Prints one line:
     total_s motion_s dwell_s lock_s idle_s errors lines step_interrupts
   motion = step timer on; dwell = in G4's delay; lock = GRBL's stepper idle lock delay at each
   full stop (stepper.c st_go_idle, $1 ms); idle = the rest (waiting for lines, M8/M9 ...).
   LINE_TIMES_FILE: for each program line the simulated time (s from the first program byte)
   its answer arrived.  GRBLSIM_ECHO=1 in the environment prints every answer to stderr.
*/
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <stdint.h>
#include "../grbl.h"
#include "avr/io.h"
#include "avr/interrupt.h"

#define CPU_HZ 16000000.0

int avr_main(void);
uint8_t orig_serial_read(void);

/* grbl-sim's serial_hooks.h renames GRBL's serial_read to orig_serial_read */
uint8_t serial_read(void) { return orig_serial_read(); }

static uint64_t now;              /* CPU cycles */
static int step_on;               /* Timer1 compare interrupt armed */
static uint64_t next_step;
static int in_isr, in_dwell;
static uint64_t t_motion, t_dwell, t_lock, t_idle;
static uint64_t n_step_isr;       /* step timer interrupts (each one CPU cycle longer than OCR1A) */

/* host */
typedef struct { char *text; int len; } line_t;
static line_t *lines;
static int n_prelude, n_lines;    /* lines[0..n_prelude) prelude, then the program */
static int next_send;             /* index of the next line to put on the wire */
static int n_answered;
static int window_bytes = 127;
static int *inflight;             /* lengths of the lines not answered yet (FIFO) */
static int inflight_head, inflight_tail, inflight_sum;
static uint64_t t0;               /* first program byte */
static int started;
static double *answer_s;
static int n_errors;
static FILE *line_times;

/* wire, host -> GRBL: bytes queued, the next one arrives at rx_next */
static char *wire;
static int wire_len, wire_pos, wire_cap;
static uint64_t rx_next;
/* wire, GRBL -> host */
static int tx_busy;
static uint64_t tx_done;
static uint8_t tx_byte;
static char answer[256];
static int answer_len;

static uint64_t byte_cycles(void) {
  uint16_t ubrr = ((uint16_t)UBRR0H << 8) | UBRR0L;
  uint64_t bit = ((UCSR0A & (1 << U2X0)) ? 8 : 16) * (uint64_t)(ubrr + 1);
  return 10 * bit;                /* start, 8 data, stop */
}

static uint64_t step_period(void) {
  static const int presc[8] = {0, 1, 8, 64, 256, 1024, 1, 1};
  int p = presc[TCCR1B & 7];
  return (uint64_t)(OCR1A + 1) * (p ? p : 1);
}

static void host_send(void) {
  while (next_send < n_lines) {
    line_t *l = &lines[next_send];
    if (inflight_sum + l->len > window_bytes) { break; }
    if (next_send == n_prelude) {
      if (n_answered < n_prelude) { break; }   /* the prelude is answered before timing starts */
      t0 = now; started = 1;
    }
    if (wire_len + l->len > wire_cap) {
      wire_cap = 2 * (wire_len + l->len);
      wire = realloc(wire, wire_cap);
    }
    if (wire_pos == wire_len) { wire_pos = wire_len = 0; rx_next = now + byte_cycles(); }
    memcpy(wire + wire_len, l->text, l->len);
    wire_len += l->len;
    inflight[inflight_tail++] = l->len;
    inflight_sum += l->len;
    next_send++;
  }
}

static void host_answer(void) {
  answer[answer_len] = 0;
  if (answer_len == 0) { return; }
  int is_ok = strncmp(answer, "ok", 2) == 0, is_err = strncmp(answer, "error", 5) == 0;
  if (is_ok || is_err) {
    if (inflight_head == inflight_tail) { return; }   /* e.g. error:7 (settings reset) at power-up */
    inflight_sum -= inflight[inflight_head++];
    int k = n_answered++;
    if (getenv("GRBLSIM_ECHO")) { fprintf(stderr, "%s <- %s", answer, lines[k].text); }
    if (is_err) { n_errors++; fprintf(stderr, "line %d: %s (%s)\n", k + 1, answer, lines[k].text); }
    if (k >= n_prelude) {
      answer_s[k - n_prelude] = (now - t0) / CPU_HZ;
    }
    host_send();
  } else if (getenv("GRBLSIM_ECHO") || (n_answered >= n_prelude && answer[0] != '[')) {
    fprintf(stderr, "grbl: %s\n", answer);
  }
}

static void account(uint64_t t) {
  uint64_t dt = t - now;
  if (!started) { now = t; return; }
  if (step_on) { t_motion += dt; }
  else if (in_dwell) { t_dwell += dt; }
  else if (in_isr) { t_lock += dt; }
  else { t_idle += dt; }
  now = t;
}

/* Fire the earliest hardware event if it is due by t_end; 0 if none is. */
static int fire_one(uint64_t t_end) {
  int on = (TIMSK1 & (1 << OCIE1A)) != 0;
  if (on && !step_on) { next_step = now + step_period(); }
  step_on = on;
  int tx_pending = !tx_busy && (UCSR0B & (1 << UDRIE0));
  if (tx_pending) {         /* the data register is empty: GRBL's UDRE interrupt loads a byte */
    interrupt_SERIAL_UDRE();
    tx_byte = UDR0; tx_busy = 1; tx_done = now + byte_cycles();
  }
  uint64_t t = UINT64_MAX;
  int which = 0;
  if (step_on && next_step < t) { t = next_step; which = 1; }
  if (wire_pos < wire_len && rx_next < t) { t = rx_next; which = 2; }
  if (tx_busy && tx_done < t) { t = tx_done; which = 3; }
  if (which == 0 || t > t_end) { return 0; }
  account(t);
  if (which == 1) {
    in_isr++;
    n_step_isr += started;
    interrupt_TIMER1_COMPA_vect();
    in_isr--;
    step_on = (TIMSK1 & (1 << OCIE1A)) != 0;
    next_step = now + step_period();
  } else if (which == 2) {
    UDR0 = wire[wire_pos++];
    rx_next = now + byte_cycles();
    in_isr++;
    interrupt_SERIAL_RX();
    in_isr--;
  } else {
    tx_busy = 0;
    if (tx_byte == '\n') { host_answer(); answer_len = 0; }
    else if (tx_byte != '\r' && answer_len < 255) { answer[answer_len++] = tx_byte; }
  }
  return 1;
}

static void finish(void) {
  double total = (now - t0) / CPU_HZ;
  printf("%.6f %.6f %.6f %.6f %.6f %d %d %llu\n", total, t_motion / CPU_HZ, t_dwell / CPU_HZ,
         t_lock / CPU_HZ, t_idle / CPU_HZ, n_errors, n_lines - n_prelude, (unsigned long long)n_step_isr);
  if (line_times) {
    for (int k = 0; k < n_lines - n_prelude; k++) { fprintf(line_times, "%.6f\n", answer_s[k]); }
    fclose(line_times);
  }
  fflush(stdout);
  exit(n_errors ? 4 : 0);
}

static long stalls;
static int booting = 1;

/* the one call added to GRBL's protocol_execute_realtime(): the main program waits here */
void sim_poll(void) {
  static int connected;
  if (booting) { return; }        /* settings_restore() below syncs too */
  if (!connected) { connected = 1; host_send(); }
  if (fire_one(UINT64_MAX)) { stalls = 0; return; }
  if (n_answered == n_lines && plan_get_current_block() == NULL && !step_on && sys.state == STATE_IDLE) {
    finish();
  }
  if (++stalls > 10000000L) {
    fprintf(stderr, "stalled at %.3f s: %d of %d lines answered, state %d\n", (now - t0) / CPU_HZ,
            n_answered, n_lines, sys.state);
    exit(5);
  }
}

static void run_for(double seconds, int dwell) {
  uint64_t t_end = now + (uint64_t)(seconds * CPU_HZ + 0.5);
  in_dwell += dwell && !in_isr;
  while (fire_one(t_end)) { }
  if (now < t_end) { account(t_end); }
  in_dwell -= dwell && !in_isr;
}

/* AVR busy waits (GRBL's delay_sec() dwell steps, delay_ms() of st_go_idle ...) */
void _delay_ms(int ms) { run_for(ms / 1000.0, 1); }
void _delay_us(int us) { run_for(us / 1e6, 0); }

static void read_lines(const char *path, int *count) {
  FILE *f = fopen(path, "r");
  if (!f) { perror(path); exit(2); }
  char buf[512];
  while (fgets(buf, sizeof buf, f)) {
    size_t n = strcspn(buf, "\r\n");
    buf[n] = '\n'; buf[n + 1] = 0;
    if (n == 0) { continue; }
    lines = realloc(lines, sizeof(line_t) * (n_lines + 1));
    lines[n_lines].text = strdup(buf);
    lines[n_lines].len = (int)n + 1;
    n_lines++; (*count)++;
  }
  fclose(f);
}

int main(int argc, char **argv) {
  int a = 1;
  while (a < argc && argv[a][0] == '-') {
    if (!strcmp(argv[a], "-w") && a + 1 < argc) { window_bytes = atoi(argv[a + 1]); a += 2; }
    else if (!strcmp(argv[a], "-l") && a + 1 < argc) {
      line_times = fopen(argv[a + 1], "w");
      if (!line_times) { perror(argv[a + 1]); return 2; }
      a += 2;
    } else { break; }
  }
  if (argc - a != 2) {
    fprintf(stderr, "usage: %s [-w RX_WINDOW] [-l LINE_TIMES_FILE] PRELUDE PROGRAM\n", argv[0]);
    return 2;
  }
  int np = 0, ng = 0;
  read_lines(argv[a], &np);
  read_lines(argv[a + 1], &ng);
  n_prelude = np;
  inflight = calloc(n_lines + 1, sizeof(int));
  answer_s = calloc(ng + 1, sizeof(double));
  settings_restore(SETTINGS_RESTORE_ALL);  /* a valid EEPROM, so start-up prints no settings dump */
  booting = 0;
  avr_main();                     /* GRBL's main(): never returns, sim_poll() ends the run */
  return 1;
}
