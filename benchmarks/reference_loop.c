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

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int signal_number) { (void)signal_number; stop_requested = 1; }

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s DURATION_S [SCHED_FIFO_PRIORITY [BUSY_WAIT_S]]\n", argv[0]);
        return 2;
    }
    const double duration = atof(argv[1]), period = 1e-3;
    const double busy_wait = argc > 3 ? atof(argv[3]) : 5e-5;   /* the controller's busy_wait parameter */
    int priority = argc > 2 ? atoi(argv[2]) : 0;
    const char *scheduling = "normal";
    if (priority > 0) {
        struct sched_param parameters = {.sched_priority = priority};
        scheduling = sched_setscheduler(0, SCHED_FIFO, &parameters) == 0 ? "SCHED_FIFO" : "normal (SCHED_FIFO refused)";
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    long capacity = (long)(duration / period) + 16, count = 0, overruns = 0, skipped = 0;
    double *periods = malloc((size_t)capacity * sizeof(double));
    if (periods == NULL) return 1;
    double due = now(), previous = -1.0;
    const double end = due + duration;
    while (!stop_requested) {
        double remaining = due - now() - busy_wait;
        if (remaining > 0) {
            struct timespec pause = {(time_t)remaining, (long)((remaining - floor(remaining)) * 1e9)};
            nanosleep(&pause, NULL);
        }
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
