/* What reference_loop.c and reference_tick.c share: SCHED_FIFO and a stop flag for SIGINT/SIGTERM,
 * the monotonic clock in seconds, the sleep before the spin, and a comparison for qsort of doubles. */
#ifndef REFERENCE_COMMON_H
#define REFERENCE_COMMON_H

#include <sched.h>
#include <signal.h>
#include <time.h>

static volatile sig_atomic_t stop_requested = 0;
static void on_signal(int signal_number) { (void)signal_number; stop_requested = 1; }

/* SCHED_FIFO at priority (0: normal scheduling) and the stop signals; what the loop runs at. */
static const char *start_loop(int priority) {
    const char *scheduling = "normal";
    if (priority > 0) {
        struct sched_param parameters = {.sched_priority = priority};
        scheduling = sched_setscheduler(0, SCHED_FIFO, &parameters) == 0 ? "SCHED_FIFO" : "normal (SCHED_FIFO refused)";
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    return scheduling;
}

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Sleep until the monotonic time `wake` (at once if it has passed); the caller spins the rest. */
static void sleep_until(double wake) {
    double remaining = wake - now();
    if (remaining > 0) {
        struct timespec pause = {(time_t)remaining, (long)((remaining - (double)(time_t)remaining) * 1e9)};
        nanosleep(&pause, NULL);
    }
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#endif
