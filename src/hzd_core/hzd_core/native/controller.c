/* HzdController.update in C: the same modes, checks, footstrike rule, output blend and reasons as
 * hzd_core/control/controller.py (the reference; test_native_controller.py compares the two). Comments
 * name the Python method each function mirrors. */
#include "hzd_tick.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

/* ------------------------------------------------------------------ small helpers */
static const hzd_gait *current_gait(const hzd_controller *controller) { return &controller->gaits[controller->current]; }

static void set_reason(char *reason, const char *format, ...) {
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(reason, HZD_REASON_SIZE, format, arguments);
    va_end(arguments);
}

/* Python's repr of a float (shortest round-trip digits, "1.0" not "1"), for the safety sentence. */
static void python_float(char *out, size_t size, double value) {
    for (int precision = 1; precision <= 17; precision++) {
        snprintf(out, size, "%.*g", precision, value);
        double parsed;
        if (sscanf(out, "%lf", &parsed) == 1 && parsed == value) break;
    }
    if (isfinite(value) && !strpbrk(out, ".e")) strncat(out, ".0", size - strlen(out) - 1);
}

/* np.minimum(np.maximum(x, -limit), limit): NaN stays NaN (fmin/fmax would drop it). */
static double clamp(double x, double limit) {
    double low = -limit;
    x = x < low ? low : x;
    return x > limit ? limit : x;
}

static void nan_fill(double *values, int count) {
    for (int i = 0; i < count; i++) values[i] = NAN;
}

/* ------------------------------------------------------------------ GaitTracker */
/* GaitTracker.phase */
static void phase(const hzd_gait *gait, const double *q, const double *dq, double time_in_step, double *tau,
                  double *dtau) {
    if (gait->phase_is_time) {
        *tau = time_in_step / gait->step_duration;
        *dtau = 1.0 / gait->step_duration;
        return;
    }
    double position = 0.0, rate = 0.0;
    for (int i = 0; i < gait->coordinates; i++) {
        position += gait->phase_coefficients[i] * q[i];
        rate += gait->phase_coefficients[i] * dq[i];
    }
    *tau = (position - gait->theta_plus) / gait->theta_span;
    *dtau = rate / gait->theta_span;
}

/* GaitTracker.desired: y_d and dy_d/dtau from the monomial rows [y; dy/dtau] */
static void tracker_desired(const hzd_gait *gait, double tau, double *position, double *slope) {
    double powers[HZD_MAX_COEFFICIENTS];
    powers[0] = 1.0;
    for (int k = 1; k < gait->coefficients; k++) powers[k] = powers[k - 1] * tau;
    int m = gait->joints, width = gait->coefficients;
    for (int row = 0; row < 2 * m; row++) {
        const double *coefficients = gait->polynomial + row * width;
        double sum = 0.0;
        for (int k = 0; k < width; k++) sum += coefficients[k] * powers[k];
        if (row < m) position[row] = sum;
        else slope[row - m] = sum;
    }
}

/* GaitTracker.feedforward: linear in the phase between the trajectory's nodes, held outside them */
static void feedforward(const hzd_gait *gait, double tau, double *torque) {
    int m = gait->joints, last = gait->nodes - 1;
    const double *nodes = gait->node_phase, *table = gait->node_torque;
    if (tau <= nodes[0]) {
        memcpy(torque, table, sizeof(double) * (size_t)m);
        return;
    }
    if (tau >= nodes[last]) {
        memcpy(torque, table + last * m, sizeof(double) * (size_t)m);
        return;
    }
    int low = 0, high = gait->nodes;               /* bisect_right(nodes, tau) - 1 */
    while (low < high) {
        int middle = (low + high) / 2;
        if (tau < nodes[middle]) high = middle;
        else low = middle + 1;
    }
    int i = low - 1;
    double weight = (tau - nodes[i]) / (nodes[i + 1] - nodes[i]);
    for (int j = 0; j < m; j++) {
        double before = table[i * m + j], after = table[(i + 1) * m + j];
        torque[j] = before + weight * (after - before);
    }
}

/* ------------------------------------------------------------------ frames and contacts */
/* HzdController._to_gait_frame */
static void to_gait_frame(const hzd_controller *controller, const hzd_state *state, double *q, double *dq) {
    const hzd_gait *gait = current_gait(controller);
    int n = gait->coordinates;
    if (!controller->mirrored) {
        memcpy(q, state->q, sizeof(double) * (size_t)n);
        memcpy(dq, state->dq, sizeof(double) * (size_t)n);
        return;
    }
    for (int row = 0; row < n; row++) {
        double position = 0.0, velocity = 0.0;
        for (int column = 0; column < n; column++) {
            double entry = gait->relabel[row * n + column];
            position += entry * state->q[column];
            velocity += entry * state->dq[column];
        }
        q[row] = position;
        dq[row] = velocity;
    }
}

/* HzdController._swing_contact */
static int swing_contact(const hzd_controller *controller, const hzd_state *state) {
    const hzd_gait *gait = current_gait(controller);
    int foot = controller->mirrored ? gait->stance_contact : gait->swing_contact;
    return foot >= 0 && foot < HZD_MAX_FEET && state->contact[foot] != 0;
}

/* ------------------------------------------------------------------ the output offset (blend.py) */
static void hermite_blend(double s, double *h0, double *dh0, double *h1, double *dh1) {
    double s2 = s * s;
    double s3 = s2 * s;
    *h0 = 1.0 - 10.0 * s3 + 15.0 * s3 * s - 6.0 * s3 * s2;
    *dh0 = -30.0 * s2 + 60.0 * s3 - 30.0 * s3 * s;
    *h1 = s - 6.0 * s3 + 8.0 * s3 * s - 3.0 * s3 * s2;
    *dh1 = 1.0 - 18.0 * s2 + 32.0 * s3 - 15.0 * s3 * s;
}

/* OutputOffset.matching */
static void offset_matching(hzd_offset *offset, int m, const double *position_error, const double *velocity_error,
                            double start, double span, int clock_is_phase, double rate) {
    offset->active = 1;
    offset->clock_is_phase = clock_is_phase;
    for (int j = 0; j < m; j++) {
        offset->position[j] = position_error[j];
        offset->slope[j] = velocity_error[j] / rate;
    }
    offset->start = start;
    offset->span = span;
}

/* HzdController._apply_offset */
static void apply_offset(hzd_controller *controller, int m, double *position, double *velocity, double tau,
                         double dtau, double now) {
    hzd_offset *offset = &controller->offset;
    double raw = ((offset->clock_is_phase ? tau : now) - offset->start) / offset->span;
    if (raw >= 1.0) {
        offset->active = 0;
        return;
    }
    double ds_dt = raw < 0.0 ? 0.0 : (offset->clock_is_phase ? dtau : 1.0) / offset->span;
    double h0, dh0, h1, dh1;
    hermite_blend(raw > 0.0 ? raw : 0.0, &h0, &dh0, &h1, &dh1);
    for (int j = 0; j < m; j++) {
        position[j] += h0 * offset->position[j] + h1 * offset->slope[j];
        velocity[j] += (dh0 * offset->position[j] + dh1 * offset->slope[j]) * ds_dt;
    }
}

/* HzdController._desired: continued linearly (C1) a little beyond [0, 1], then held */
static void desired(const hzd_controller *controller, const hzd_gait *gait, double tau, double *position,
                    double *slope) {
    if (tau >= 0.0 && tau <= 1.0) {
        tracker_desired(gait, tau, position, slope);
        return;
    }
    double margin = controller->config.phase_overshoot;
    double end = tau > 1.0 ? 1.0 : 0.0;
    tracker_desired(gait, end, position, slope);
    double beyond = tau - end;
    int m = gait->joints;
    if (fabs(beyond) >= margin) {
        double step = copysign(margin, beyond);
        for (int j = 0; j < m; j++) {
            position[j] = position[j] + slope[j] * step;
            slope[j] = 0.0 * slope[j];
        }
        return;
    }
    for (int j = 0; j < m; j++) position[j] = position[j] + slope[j] * beyond;
}

/* ------------------------------------------------------------------ modes */
static void info_of(const hzd_controller *controller, double now, const hzd_state *state, const double *torque,
                    int impact, const double *position, const double *velocity, hzd_info *info) {
    int m = current_gait(controller)->joints;
    info->stamp = now;
    info->mode = controller->mode;
    info->impact = impact;
    info->tau = controller->mode == HZD_MODE_WALKING ? controller->tau : NAN;
    info->steps = controller->steps;
    info->mirrored = controller->mirrored;
    info->has_state = state != NULL;
    memcpy(info->torque, torque, sizeof(double) * (size_t)m);
    if (position == NULL) {
        nan_fill(info->position, m);
        nan_fill(info->velocity, m);
    } else {
        memcpy(info->position, position, sizeof(double) * (size_t)m);
        memcpy(info->velocity, velocity, sizeof(double) * (size_t)m);
    }
}

/* HzdController._enter_damping */
static void enter_damping(hzd_controller *controller, const char *reason) {
    controller->mode = HZD_MODE_DAMPING;
    if (reason != controller->reason) snprintf(controller->reason, HZD_REASON_SIZE, "%s", reason);
    controller->offset.active = 0;
}

/* HzdController._damping: u = -kd_damping * dq from a fresh state only; non-finite velocities count as zero */
static void damping(hzd_controller *controller, const hzd_state *state, double now, double *torque, hzd_info *info) {
    const hzd_gait *gait = current_gait(controller);
    const hzd_config *config = &controller->config;
    int m = gait->joints;
    for (int j = 0; j < m; j++) torque[j] = 0.0;
    if (state != NULL && now - state->stamp <= config->stale_timeout) {
        for (int j = 0; j < m; j++) {
            double velocity = state->dq[gait->joint_index[j]];
            if (!isfinite(velocity)) velocity = 0.0;
            torque[j] = clamp(-config->kd_damping[j] * velocity, config->torque_limit[j]);
        }
    }
    info_of(controller, now, state, torque, 0, NULL, NULL, info);
}

static void idle(hzd_controller *controller, const hzd_state *state, double now, double *torque, hzd_info *info) {
    int m = current_gait(controller)->joints;
    for (int j = 0; j < m; j++) torque[j] = 0.0;
    info_of(controller, now, state, torque, 0, NULL, NULL, info);
}

/* HzdController._state_problem: 1 and the sentence in reason, or 0. stale: 1 when the problem is staleness
 * (or no state), which leaves a waiting controller waiting instead of damping. */
static int state_problem(const hzd_controller *controller, const hzd_state *state, double now, char *reason,
                         int *stale) {
    const hzd_config *config = &controller->config;
    *stale = 1;
    if (state == NULL) {
        set_reason(reason, "no state from the hardware");
        return 1;
    }
    double age = now - state->stamp;
    if (age > config->stale_timeout) {
        set_reason(reason, "stale state: %.1f ms old (limit %.1f ms)", age * 1e3, config->stale_timeout * 1e3);
        return 1;
    }
    *stale = 0;
    int n = current_gait(controller)->coordinates;
    double squares = 0.0;      /* NaN and inf propagate through the sum, as through q @ q + dq @ dq */
    for (int i = 0; i < n; i++) squares += state->q[i] * state->q[i] + state->dq[i] * state->dq[i];
    if (!isfinite(squares)) {
        set_reason(reason, "non-finite value in the measured q or dq");
        return 1;
    }
    if (config->check_status && state->status) {
        set_reason(reason, "driver status 0x%x", state->status);
        return 1;
    }
    for (int k = 0; k < config->safety_count; k++) {       /* SafetyLimits.violation: the first offending one */
        double value = state->q[config->safety_index[k]];
        if (value < config->safety_low[k] || value > config->safety_high[k]) {
            char low[40], high[40];
            python_float(low, sizeof low, config->safety_low[k]);
            python_float(high, sizeof high, config->safety_high[k]);
            set_reason(reason, "%s = %.4f outside safety range [%s, %s]", config->safety_names[k], value, low, high);
            return 1;
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ walking */
/* HzdController._start_walking */
static void start_walking(hzd_controller *controller, const hzd_state *state, double now) {
    const hzd_config *config = &controller->config;
    const hzd_gait *gait = current_gait(controller);
    int mirrored = 0;
    if (config->initial_stance == HZD_STANCE_LEFT) {
        mirrored = 1;
    } else if (config->initial_stance == HZD_STANCE_AUTO) {
        int touching = 0, foot = -1;
        for (int i = 0; i < config->feet && i < HZD_MAX_FEET; i++) {
            if (state->contact[i]) {
                touching++;
                foot = i;
            }
        }
        if (touching == 1) mirrored = foot != gait->stance_contact;
    }
    controller->mirrored = mirrored;
    controller->step_start = now;
    controller->swing_contact_before = swing_contact(controller, state);
    controller->offset.active = 0;
    controller->mode = HZD_MODE_WALKING;
    controller->reason[0] = '\0';
    if (config->filter_enabled && config->startup_blend_time > 0) {
        double q[HZD_MAX_COORDINATES], dq[HZD_MAX_COORDINATES], tau, dtau;
        double position[HZD_MAX_JOINTS], slope[HZD_MAX_JOINTS], position_error[HZD_MAX_JOINTS],
            velocity_error[HZD_MAX_JOINTS];
        to_gait_frame(controller, state, q, dq);
        phase(gait, q, dq, 0.0, &tau, &dtau);
        desired(controller, gait, tau, position, slope);
        for (int j = 0; j < gait->joints; j++) {
            position_error[j] = q[gait->joint_index[j]] - position[j];
            velocity_error[j] = dq[gait->joint_index[j]] - slope[j] * dtau;
        }
        offset_matching(&controller->offset, gait->joints, position_error, velocity_error, now,
                        config->startup_blend_time, 0, 1.0 / config->startup_blend_time);
    }
}

/* HzdController._is_footstrike: a touchdown edge late enough in the phase, or the phase well past 1 */
static int is_footstrike(const hzd_controller *controller, double tau, int swing_down, double now) {
    const hzd_config *config = &controller->config;
    if (now - controller->step_start < config->min_step_fraction * current_gait(controller)->step_duration) return 0;
    int touched_down = swing_down && !controller->swing_contact_before && tau > config->contact_min_phase;
    return touched_down || tau >= 1.0 + config->phase_overshoot;
}

/* HzdController._footstrike: relabel the legs, restart the phase, take a pending gait, start the blend */
static void footstrike(hzd_controller *controller, const hzd_state *state, double now, double tau_before, double *q,
                       double *dq, double *tau, double *dtau) {
    const hzd_config *config = &controller->config;
    controller->last_impact_phase = tau_before;
    controller->mirrored = !controller->mirrored;
    controller->steps++;
    controller->step_start = now;
    if (controller->pending >= 0) {
        controller->current = controller->pending;
        controller->pending = -1;
        controller->gait_switches++;
    }
    const hzd_gait *gait = current_gait(controller);
    int m = gait->joints;
    controller->swing_contact_before = swing_contact(controller, state);
    to_gait_frame(controller, state, q, dq);
    phase(gait, q, dq, 0.0, tau, dtau);
    controller->offset.active = 0;
    if (!config->filter_enabled) return;
    double reference_position[HZD_MAX_JOINTS], position[HZD_MAX_JOINTS], slope[HZD_MAX_JOINTS];
    double position_error[HZD_MAX_JOINTS], velocity_error[HZD_MAX_JOINTS];
    for (int j = 0; j < m; j++) reference_position[j] = q[gait->joint_index[j]];
    if (config->filter_reference_command && controller->has_last_command) {
        for (int row = 0; row < m; row++) {
            if (!controller->mirrored) {
                reference_position[row] = controller->last_position[row];
                continue;
            }
            double sum = 0.0;
            for (int column = 0; column < m; column++)
                sum += gait->relabel_joints[row * m + column] * controller->last_position[column];
            reference_position[row] = sum;
        }
    }
    desired(controller, gait, *tau, position, slope);
    for (int j = 0; j < m; j++) {
        position_error[j] = reference_position[j] - position[j];
        velocity_error[j] = dq[gait->joint_index[j]] - slope[j] * *dtau;
    }
    double nominal_rate = 1.0 / gait->step_duration;
    double rate = *dtau > 0.5 * nominal_rate ? *dtau : 0.5 * nominal_rate;     /* max(dtau, 0.5 * nominal) */
    offset_matching(&controller->offset, m, position_error, velocity_error, *tau, config->blend_fraction, 1,
                    rate / config->blend_fraction);
}

/* HzdController._track */
static void track(hzd_controller *controller, const hzd_state *state, double now, double *torque, hzd_info *info) {
    const hzd_config *config = &controller->config;
    const hzd_gait *gait = current_gait(controller);
    double q[HZD_MAX_COORDINATES], dq[HZD_MAX_COORDINATES], tau, dtau;
    to_gait_frame(controller, state, q, dq);
    phase(gait, q, dq, now - controller->step_start, &tau, &dtau);

    int swing_down = swing_contact(controller, state);
    int impact = is_footstrike(controller, tau, swing_down, now);
    controller->swing_contact_before = swing_down;
    if (impact) {
        footstrike(controller, state, now, tau, q, dq, &tau, &dtau);
        gait = current_gait(controller);
    }
    controller->tau = tau;

    int m = gait->joints;
    double position[HZD_MAX_JOINTS], velocity[HZD_MAX_JOINTS], slope[HZD_MAX_JOINTS];
    desired(controller, gait, tau, position, slope);
    for (int j = 0; j < m; j++) velocity[j] = slope[j] * dtau;
    if (controller->offset.active) apply_offset(controller, m, position, velocity, tau, dtau, now);

    double squares = 0.0;
    double feed[HZD_MAX_JOINTS];
    if (config->feedforward) feedforward(gait, tau, feed);
    for (int j = 0; j < m; j++) {
        int i = gait->joint_index[j];
        double value = config->kp[j] * (position[j] - q[i]) + config->kd[j] * (velocity[j] - dq[i]);
        if (config->feedforward) value = value + feed[j];
        torque[j] = clamp(value, config->torque_limit[j]);
        squares += torque[j] * torque[j];
    }
    if (!isfinite(squares)) {          /* NaN survives the clamp: a bad gait or a bug; never sent */
        char reason[HZD_REASON_SIZE];
        set_reason(reason, "non-finite torque at phase %.3f (the gait's outputs or feed-forward)", tau);
        enter_damping(controller, reason);
        damping(controller, state, now, torque, info);
        return;
    }
    if (controller->mirrored) {        /* back to the robot's frame: R_a^T */
        double frame[3][HZD_MAX_JOINTS];
        const double *vectors[3] = {torque, position, velocity};
        for (int v = 0; v < 3; v++)
            for (int row = 0; row < m; row++) {
                double sum = 0.0;
                for (int column = 0; column < m; column++)
                    sum += gait->relabel_joints[column * m + row] * vectors[v][column];
                frame[v][row] = sum;
            }
        memcpy(torque, frame[0], sizeof(double) * (size_t)m);
        memcpy(position, frame[1], sizeof(double) * (size_t)m);
        memcpy(velocity, frame[2], sizeof(double) * (size_t)m);
    }
    memcpy(controller->last_position, position, sizeof(double) * (size_t)m);
    memcpy(controller->last_velocity, velocity, sizeof(double) * (size_t)m);
    controller->has_last_command = 1;
    info_of(controller, now, state, torque, impact, position, velocity, info);
}

/* ------------------------------------------------------------------ the API */
void hzd_controller_init(hzd_controller *controller, const hzd_config *config, const hzd_gait *gait) {
    memset(controller, 0, sizeof *controller);
    controller->config = *config;
    controller->gaits[0] = *gait;
    controller->current = 0;
    controller->pending = -1;
    controller->mode = HZD_MODE_WAITING;
    set_reason(controller->reason, "no state yet");
    controller->swing_contact_before = 1;
    controller->tau = NAN;
    controller->last_impact_phase = NAN;
}

void hzd_controller_set_config(hzd_controller *controller, const hzd_config *config) { controller->config = *config; }

void hzd_controller_request_gait(hzd_controller *controller, const hzd_gait *gait) {
    int slot = 1 - controller->current;         /* the current gait is never written; a newer request wins */
    controller->gaits[slot] = *gait;
    controller->pending = slot;
}

void hzd_controller_reset(hzd_controller *controller) { controller->reset_requested = 1; }

void hzd_controller_fault(hzd_controller *controller, const char *reason) {
    snprintf(controller->fault_reason, HZD_REASON_SIZE, "%s", reason);
    controller->fault_requested = 1;
}

void hzd_controller_update(hzd_controller *controller, const hzd_state *state, double now, double *torque,
                           hzd_info *info) {
    if (controller->reset_requested) {
        controller->reset_requested = 0;
        controller->mode = HZD_MODE_WAITING;
        set_reason(controller->reason, "reset");
        controller->offset.active = 0;
    }
    if (controller->fault_requested) {
        controller->fault_requested = 0;
        enter_damping(controller, controller->fault_reason);
    }
    if (controller->mode == HZD_MODE_DAMPING) {
        damping(controller, state, now, torque, info);
        return;
    }
    char problem[HZD_REASON_SIZE];
    int stale;
    if (state_problem(controller, state, now, problem, &stale)) {
        if (controller->mode == HZD_MODE_WAITING && stale) {
            snprintf(controller->reason, HZD_REASON_SIZE, "%s", problem);
            idle(controller, state, now, torque, info);
            return;
        }
        enter_damping(controller, problem);
        damping(controller, state, now, torque, info);
        return;
    }
    if (controller->mode == HZD_MODE_WAITING) start_walking(controller, state, now);
    track(controller, state, now, torque, info);
}
