/* The tick: ControlLoop._tick (read with state_wait, update, write, sample to the ring) in one call. */
#include "hzd_tick.h"

#include <math.h>
#include <poll.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

static double monotonic(void) {
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
}

/* ControlLoop.read_state: the newest state; when it is older than two periods, wait up to state_wait
 * for the board's next packet (the board and the controller share a CPU; see loop.py). */
static int read_state(hzd_tick_context *context) {
    hzd_driver *driver = context->driver;
    int result = hzd_driver_read(driver);
    if (result < 0 || context->state_wait <= 0.0 || !driver->has_state) return result;
    if (hzd_driver_now(driver) - driver->state.stamp <= 2.0 * context->period) return result;
    context->state_waits++;
    struct pollfd wanted = {.fd = driver->fd, .events = POLLIN};
    int timeout_ms = (int)ceil(context->state_wait * 1e3);
    if (poll(&wanted, 1, timeout_ms) <= 0) return result;
    context->state_waits_answered++;
    return hzd_driver_read(driver);
}

/* SampleRing.write: fill slot written % capacity, then publish it by incrementing the counter. */
static void write_sample(hzd_tick_context *context) {
    if (context->ring_header == NULL) return;
    const hzd_info *info = &context->info;
    const hzd_driver *driver = context->driver;
    int n = driver->protocol.coordinates, m = driver->protocol.joints;
    uint64_t written = __atomic_load_n(&context->ring_header[0], __ATOMIC_RELAXED);
    double *record = context->ring_records + (int64_t)(written % (uint64_t)context->ring_capacity) * context->ring_width;
    record[0] = info->stamp;
    record[1] = (double)info->steps;
    double *cursor = record + 3;
    if (driver->has_state) {
        record[2] = 1.0;
        memcpy(cursor, driver->state.q, sizeof(double) * (size_t)n);
        memcpy(cursor + n, driver->state.dq, sizeof(double) * (size_t)n);
    } else {
        record[2] = 0.0;
    }
    cursor += 2 * n;
    memcpy(cursor, info->position, sizeof(double) * (size_t)m);
    memcpy(cursor + m, info->velocity, sizeof(double) * (size_t)m);
    memcpy(cursor + 2 * m, info->torque, sizeof(double) * (size_t)m);
    __atomic_store_n(&context->ring_header[0], written + 1, __ATOMIC_RELEASE);
}

static const char *error_name(int error) {
    switch (error) {
    case HZD_ERROR_NONFINITE_COMMAND: return "NonFiniteCommand: non-finite torque command: drives disabled";
    case HZD_ERROR_TORQUE_SHAPE: return "ValueError: torque has the wrong number of entries";
    case HZD_ERROR_SOCKET: return "OSError: the socket failed";
    case HZD_ERROR_NOT_CONFIGURED: return "RuntimeError: the endpoint is not open";
    default: return "RuntimeError: unknown tick error";
    }
}

/* As ControlLoop._tick's except branch: report, fault the controller (it damps from the next tick) and
 * write zero torque. */
static int fail(hzd_tick_context *context, int error) {
    context->last_error = error;
    if (error == HZD_ERROR_SOCKET)
        snprintf(context->error_text, sizeof context->error_text, "%s (errno %d)", error_name(error),
                 context->driver->last_errno);
    else
        snprintf(context->error_text, sizeof context->error_text, "%s", error_name(error));
    char reason[HZD_REASON_SIZE];
    snprintf(reason, sizeof reason, "control tick raised %s", context->error_text);
    hzd_controller_fault(context->controller, reason);
    double zero[HZD_MAX_JOINTS] = {0};
    int written = hzd_driver_write(context->driver, zero);
    if (written < 0) {
        size_t used = strlen(context->error_text);
        snprintf(context->error_text + used, sizeof context->error_text - used, "; zero-torque write raised %s",
                 error_name(written));
    }
    return error;
}

int hzd_tick(hzd_tick_context *context) {
    double *phases = context->phase_seconds;
    for (int i = 0; i < HZD_PHASES; i++) phases[i] = 0.0;
    double start = monotonic();
    int result = read_state(context);
    double read = monotonic();
    phases[HZD_PHASE_READ] = read - start;
    if (result < 0) return fail(context, result);
    hzd_driver *driver = context->driver;
    hzd_controller_update(context->controller, driver->has_state ? &driver->state : NULL, hzd_driver_now(driver),
                          context->torque, &context->info);
    double updated = monotonic();
    phases[HZD_PHASE_UPDATE] = updated - read;
    result = hzd_driver_write(driver, context->torque);
    double wrote = monotonic();
    phases[HZD_PHASE_WRITE] = wrote - updated;
    if (result < 0) return fail(context, result);
    write_sample(context);
    phases[HZD_PHASE_SINK] = monotonic() - wrote;
    return HZD_OK;
}

void hzd_layout_sizes(int64_t *sizes) {
    int64_t values[] = {
        sizeof(hzd_protocol), sizeof(hzd_state), sizeof(hzd_driver_counters), sizeof(hzd_driver), sizeof(hzd_gait),
        sizeof(hzd_config), sizeof(hzd_offset), sizeof(hzd_info), sizeof(hzd_controller), sizeof(hzd_tick_context),
    };
    memcpy(sizes, values, sizeof values);
}
