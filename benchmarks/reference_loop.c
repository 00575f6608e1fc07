/* The machine's limit for a 1 kHz loop: the sleep-then-spin pattern of hzd_controller.loop, in C.
 *
 * Tick k is due at start + k * period; the loop sleeps until busy_wait before the deadline, spins for
 * the rest, does nothing (an empty tick), and counts an overrun when it finishes after the next
 * deadline (then skips the ticks already past, as the Python loop does). Runs for DURATION seconds or
 * until SIGINT/SIGTERM, then prints one JSON line of period statistics.
 *
 *   gcc -O2 -o reference_loop reference_loop.c && ./reference_loop DURATION [SCHED_FIFO_PRIORITY [BUSY_WAIT_S]]
 */
#define _GNU_SOURCE
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "reference_common.h"

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s DURATION_S [SCHED_FIFO_PRIORITY [BUSY_WAIT_S]]\n", argv[0]);
        return 2;
    }
    const double duration = atof(argv[1]), period = 1e-3;
    const double busy_wait = argc > 3 ? atof(argv[3]) : 5e-5;   /* the controller's busy_wait parameter */
    const char *scheduling = start_loop(argc > 2 ? atoi(argv[2]) : 0);
    long capacity = (long)(duration / period) + 16, count = 0, overruns = 0, skipped = 0;
    double *periods = malloc((size_t)capacity * sizeof(double));
    if (periods == NULL) return 1;
    double due = now(), previous = -1.0;
    const double end = due + duration;
    while (!stop_requested) {
        sleep_until(due - busy_wait);
        while (now() < due) {}
        double started = now();
        if (started > end) break;
        if (previous >= 0 && count < capacity) periods[count++] = started - previous;
        previous = started;
        due += period;
        double finished = now();
        if (finished > due) {
            overruns++;
            long missed = (long)((finished - due) / period) + 1;
            skipped += missed;
            due += (double)missed * period;
        }
    }
    qsort(periods, (size_t)count, sizeof(double), by_value);
    double p50 = count ? periods[count / 2] : NAN, p99 = count ? periods[(long)(0.99 * (double)(count - 1))] : NAN;
    double worst = count ? periods[count - 1] : NAN;
    printf("{\"ticks\": %ld, \"period_p50_ms\": %.4f, \"period_p99_ms\": %.4f, \"period_max_ms\": %.4f, "
           "\"overruns\": %ld, \"skipped\": %ld, \"scheduling\": \"%s\"}\n",
           count + 1, 1e3 * p50, 1e3 * p99, 1e3 * worst, overruns, skipped, scheduling);
    free(periods);
    return 0;
}
