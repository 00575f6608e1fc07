/* What a compiled AMBER-3M tick would cost in the running stack: the controller's per-tick work in C.
 *
 * The same sleep-then-spin 1 kHz loop as reference_loop.c, whose tick does, on real loopback UDP
 * sockets, what hzd_controller's Python tick does while walking: receive one 81-byte STATE packet,
 * check its header, length and CRC-32 (zlib, as the protocol), decode the encoder counts and boom
 * fields to q and dq in radians, compute the phase (a linear function of q), evaluate the four
 * degree-5 Bezier outputs and their slopes, PD with feed-forward and the torque clamp, refuse a
 * non-finite torque, convert to motor current and send one 44-byte COMMAND with its CRC. The STATE is
 * sent from a second socket just before the tick (outside the timed part), as the board would have.
 * No footstrike relabelling and no output blend: those are branches taken once a step.
 *
 * Run beside the demo on the controller's CPU (bench_stack.py --reference-tick does), it answers the
 * question the Python tick cannot: how much of the 50 us compute target is the machine's.
 * Prints one JSON line: tick compute p50/p99/max (us) and the period statistics.
 *
 *   gcc -O2 -o reference_tick reference_tick.c -lz -lm && ./reference_tick DURATION [SCHED_FIFO_PRIORITY [BUSY_WAIT_S]]
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <math.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>
#include <zlib.h>

enum { JOINTS = 4, COORDINATES = 7, DEGREE = 5, STATE_SIZE = 81, COMMAND_SIZE = 44, HEADER_SIZE = 18 };

#include "reference_common.h"

/* ------------------------------------------------------------------ the packets (protocol.py's layout) */
static void put_header(uint8_t *packet, uint8_t kind, uint32_t sequence, uint64_t timestamp_us) {
    memcpy(packet, "AMB3", 4);
    packet[4] = 1;
    packet[5] = kind;
    memcpy(packet + 6, &sequence, 4);
    memcpy(packet + 10, &timestamp_us, 8);
}

static void put_crc(uint8_t *packet, size_t size) {
    uint32_t crc = (uint32_t)crc32(0L, packet, (uInt)(size - 4));
    memcpy(packet + size - 4, &crc, 4);
}

static void build_state(uint8_t *packet, uint32_t sequence, double phase) {
    put_header(packet, 1, sequence, (uint64_t)sequence * 1000u);
    int32_t counts[JOINTS], rates[JOINTS];
    for (int j = 0; j < JOINTS; j++) {
        counts[j] = (int32_t)(40000.0 * sin(phase + j));
        rates[j] = (int32_t)(90000.0 * cos(phase + j));
    }
    float boom[5] = {(float)(0.3 * phase), 0.8f, 0.0f, 0.37f, 0.0f};
    int32_t pitch_counts = 120;
    uint8_t contact = 1;
    uint16_t status = 0;
    uint8_t *body = packet + HEADER_SIZE;
    memcpy(body, counts, 16);
    memcpy(body + 16, rates, 16);
    memcpy(body + 32, &boom[0], 8);           /* x, z */
    memcpy(body + 40, &pitch_counts, 4);
    memcpy(body + 44, &boom[2], 12);          /* dx, dz, dpitch */
    body[56] = contact;
    memcpy(body + 57, &status, 2);
    put_crc(packet, STATE_SIZE);
}

/* ------------------------------------------------------------------ the tick */
static double bernstein(int degree, int k, double tau) {
    double binomial = 1.0;
    for (int i = 1; i <= k; i++) binomial = binomial * (degree - k + i) / i;
    return binomial * pow(tau, k) * pow(1.0 - tau, degree - k);
}

typedef struct {
    double alpha[JOINTS][DEGREE + 1];         /* Bezier coefficients of the outputs */
    double phase_coefficients[COORDINATES], theta_plus, theta_span;
    double kp, kd, torque_limit, torque_per_amp, counts_per_radian, pitch_counts_per_radian;
    uint32_t command_sequence;
} Controller;

static int tick(Controller *c, int driver, const struct sockaddr_in *board, uint8_t *scratch) {
    uint8_t packet[128];
    ssize_t size = recv(driver, packet, sizeof packet, MSG_DONTWAIT);
    if (size != STATE_SIZE || memcmp(packet, "AMB3\x01\x01", 6) != 0) return -1;
    uint32_t crc;
    memcpy(&crc, packet + STATE_SIZE - 4, 4);
    if (crc != (uint32_t)crc32(0L, packet, STATE_SIZE - 4)) return -1;
    uint32_t sequence;
    memcpy(&sequence, packet + 6, 4);

    const uint8_t *body = packet + HEADER_SIZE;
    int32_t counts[JOINTS], rates[JOINTS], pitch_counts;
    float boom[5];
    memcpy(counts, body, 16);
    memcpy(rates, body + 16, 16);
    memcpy(&boom[0], body + 32, 8);
    memcpy(&pitch_counts, body + 40, 4);
    memcpy(&boom[2], body + 44, 12);
    double q[COORDINATES] = {boom[0], boom[1], pitch_counts / c->pitch_counts_per_radian};
    double dq[COORDINATES] = {boom[2], boom[3], boom[4]};
    for (int j = 0; j < JOINTS; j++) {
        q[3 + j] = counts[j] / c->counts_per_radian;
        dq[3 + j] = rates[j] / c->counts_per_radian;
    }

    double theta = 0.0, dtheta = 0.0;
    for (int i = 0; i < COORDINATES; i++) {
        theta += c->phase_coefficients[i] * q[i];
        dtheta += c->phase_coefficients[i] * dq[i];
    }
    double tau = (theta - c->theta_plus) / c->theta_span, dtau = dtheta / c->theta_span;
    tau = tau < 0.0 ? 0.0 : (tau > 1.0 ? 1.0 : tau);

    float current[JOINTS];
    for (int j = 0; j < JOINTS; j++) {
        /* y_d = sum alpha_k B_k^M(tau);  dy_d/dtau = M sum (alpha_k+1 - alpha_k) B_k^M-1(tau) */
        double position = 0.0, slope = 0.0;
        for (int k = 0; k <= DEGREE; k++) {
            position += c->alpha[j][k] * bernstein(DEGREE, k, tau);
            if (k < DEGREE) slope += DEGREE * (c->alpha[j][k + 1] - c->alpha[j][k]) * bernstein(DEGREE - 1, k, tau);
        }
        double torque = c->kp * (position - q[3 + j]) + c->kd * (slope * dtau - dq[3 + j]);
        if (!isfinite(torque)) return -2;                                 /* damping, in the real one */
        torque = fmax(-c->torque_limit, fmin(c->torque_limit, torque));
        current[j] = (float)(torque / c->torque_per_amp);
    }

    put_header(scratch, 2, ++c->command_sequence, (uint64_t)(now() * 1e6));
    scratch[18] = 0;                                                       /* CURRENT */
    scratch[19] = 1;                                                       /* ENABLE */
    memcpy(scratch + 20, &sequence, 4);
    memcpy(scratch + 24, current, 16);
    put_crc(scratch, COMMAND_SIZE);
    return sendto(driver, scratch, COMMAND_SIZE, 0, (const struct sockaddr *)board, sizeof *board) == COMMAND_SIZE
               ? 0 : -3;
}

/* ------------------------------------------------------------------ sockets and the loop */
static int bound_socket(struct sockaddr_in *address) {
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    memset(address, 0, sizeof *address);
    address->sin_family = AF_INET;
    address->sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t length = sizeof *address;
    if (fd < 0 || bind(fd, (struct sockaddr *)address, length) != 0 ||
        getsockname(fd, (struct sockaddr *)address, &length) != 0) return -1;
    return fd;
}

static double percentile(double *sorted, long count, double q) {
    return count ? sorted[(long)(q * (double)(count - 1))] : NAN;
}

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: %s DURATION_S [SCHED_FIFO_PRIORITY [BUSY_WAIT_S]]\n", argv[0]);
        return 2;
    }
    const double duration = atof(argv[1]), period = 1e-3;
    const double busy_wait = argc > 3 ? atof(argv[3]) : 5e-5;
    const char *scheduling = start_loop(argc > 2 ? atoi(argv[2]) : 0);

    struct sockaddr_in board_address, driver_address;
    int board = bound_socket(&board_address), driver = bound_socket(&driver_address);
    if (board < 0 || driver < 0) { perror("socket"); return 1; }
    Controller controller = {.theta_plus = -0.2, .theta_span = 0.4, .kp = 200.0, .kd = 20.0, .torque_limit = 60.0,
                             .torque_per_amp = 23.13, .counts_per_radian = 8192 * 91.4286 / (2 * M_PI),
                             .pitch_counts_per_radian = 8192 * 3.0 / (2 * M_PI)};
    for (int j = 0; j < JOINTS; j++)
        for (int k = 0; k <= DEGREE; k++) controller.alpha[j][k] = 0.1 * sin(j + 0.7 * k);
    controller.phase_coefficients[2] = -1.0;
    controller.phase_coefficients[3] = -1.0;
    controller.phase_coefficients[4] = -0.5;

    long capacity = (long)(duration / period) + 16, count = 0, ticks = 0, overruns = 0, failures = 0;
    double *periods = malloc((size_t)capacity * sizeof(double)), *computes = malloc((size_t)capacity * sizeof(double));
    if (periods == NULL || computes == NULL) return 1;
    uint8_t state[STATE_SIZE], command[COMMAND_SIZE], drained[128];
    double due = now(), previous = -1.0;
    const double end = due + duration;
    while (!stop_requested) {
        sleep_until(due - busy_wait);
        build_state(state, (uint32_t)ticks + 1, 1e-3 * (double)ticks);      /* the board's packet, untimed */
        sendto(board, state, STATE_SIZE, 0, (struct sockaddr *)&driver_address, sizeof driver_address);
        while (now() < due) {}
        double started = now();
        if (started > end) break;
        failures += tick(&controller, driver, &board_address, command) != 0;
        double finished = now();
        if (count < capacity) {
            computes[count] = finished - started;
            if (previous >= 0) periods[count] = started - previous;
            count++;
        }
        previous = started;
        ticks++;
        while (recv(board, drained, sizeof drained, MSG_DONTWAIT) > 0) {}   /* the board reads it, untimed */
        due += period;
        if (finished > due) {
            overruns++;
            due += floor((finished - due) / period + 1.0) * period;
        }
    }
    qsort(computes, (size_t)count, sizeof(double), by_value);
    qsort(periods + 1, (size_t)(count > 1 ? count - 1 : 0), sizeof(double), by_value);
    printf("{\"ticks\": %ld, \"compute_p50_us\": %.2f, \"compute_p99_us\": %.2f, \"compute_max_us\": %.2f, "
           "\"period_p99_ms\": %.4f, \"overruns\": %ld, \"failed_ticks\": %ld, \"scheduling\": \"%s\"}\n",
           ticks, 1e6 * percentile(computes, count, 0.5), 1e6 * percentile(computes, count, 0.99),
           1e6 * (count ? computes[count - 1] : NAN), 1e3 * percentile(periods + 1, count - 1, 0.99), overruns,
           failures, scheduling);
    return 0;
}
