/* PacketHardware + UdpEndpoint + the drivers' commands in C (hzd_tick.h), rule for rule as the Python reference:
 *
 * - hzd_core.udp.UdpEndpoint: poll() drains up to HZD_MAX_DRAIN datagrams, drops and counts what is not
 *   accepted (foreign sender, truncated, malformed, checksum, out of order, stale), takes a restarted peer by
 *   its answer to this session (boot nonce, echoed session and command sequence), a forged jump never;
 * - hzd_core.framing.Framing.check and the protocols' decode_state: the same verdicts in the same classes;
 * - hzd_core.hardware.PacketHardware: read/write/activate/deactivate, the state watchdog, no ENABLE from a state
 *   that answers no recent command of this session, non-finite refusal;
 * - amber_driver / atalante_driver transmissions: torque clamp, / torque_per_amp, current clamp, then (Atalante)
 *   the rate limit from the last current; described by hzd_protocol, so one code path serves both robots.
 */
#include "hzd_tick.h"

#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <zlib.h>

#define PACKET_STATE 1                   /* hzd_core.framing.PacketType */
#define PACKET_COMMAND 2
#define FLAG_ENABLE 1u
#define CRC_SIZE 4

/* ------------------------------------------------------------------ little-endian, unaligned */
static uint16_t get_u16(const uint8_t *p) { uint16_t v; memcpy(&v, p, sizeof v); return v; }
static uint32_t get_u32(const uint8_t *p) { uint32_t v; memcpy(&v, p, sizeof v); return v; }
static uint64_t get_u64(const uint8_t *p) { uint64_t v; memcpy(&v, p, sizeof v); return v; }
static void put_u32(uint8_t *p, uint32_t v) { memcpy(p, &v, sizeof v); }
static void put_u64(uint8_t *p, uint64_t v) { memcpy(p, &v, sizeof v); }

static double field_value(const uint8_t *data, const hzd_field *field) {
    const uint8_t *p = data + field->offset;
    switch (field->type) {
    case HZD_FIELD_I32: { int32_t v; memcpy(&v, p, sizeof v); return (double)v; }
    case HZD_FIELD_F32: { float v; memcpy(&v, p, sizeof v); return (double)v; }
    default: { double v; memcpy(&v, p, sizeof v); return v; }
    }
}

static uint32_t crc_of(const uint8_t *data, size_t size) {
    return (uint32_t)crc32(0L, data, (uInt)size);
}

/* ------------------------------------------------------------------ codec */
/* Framing.check: the verdicts of its slow path (the fast path gives the same answers). */
static int check_frame(const hzd_protocol *protocol, const uint8_t *data, size_t size) {
    size_t expected = (size_t)protocol->state_size;
    if (size < HZD_HEADER_SIZE) return HZD_TRUNCATED;
    if (memcmp(data, protocol->magic, 4) != 0) return HZD_MALFORMED;
    if (data[4] != (uint8_t)protocol->version) return HZD_MALFORMED;
    if (data[5] != PACKET_STATE && data[5] != PACKET_COMMAND) return HZD_MALFORMED;   /* unknown type */
    if (data[5] != PACKET_STATE) return HZD_MALFORMED;                                 /* the wrong type */
    if (size < expected) return HZD_TRUNCATED;
    if (size > expected) return HZD_MALFORMED;
    if (get_u32(data + expected - CRC_SIZE) != crc_of(data, expected - CRC_SIZE)) return HZD_CHECKSUM;
    return HZD_OK;
}

int hzd_decode_state(const hzd_protocol *protocol, const uint8_t *data, size_t size, double stamp, hzd_state *out) {
    int verdict = check_frame(protocol, data, size);
    if (verdict != HZD_OK) return verdict;
    /* require_finite, then check_contact_bits: both MALFORMED */
    for (int k = 0; k < protocol->finite_count; k++)
        if (!isfinite(field_value(data, &protocol->finite[k]))) return HZD_MALFORMED;
    uint8_t contact = data[protocol->contact_offset];
    unsigned feet_mask = (1u << protocol->feet) - 1u;
    if (contact & ~feet_mask) return HZD_MALFORMED;

    out->stamp = stamp;
    for (int k = 0; k < protocol->coordinates; k++) {
        out->q[k] = field_value(data, &protocol->q[k]) / protocol->q[k].scale;
        out->dq[k] = field_value(data, &protocol->dq[k]) / protocol->dq[k].scale;
    }
    for (int k = 0; k < HZD_MAX_FEET; k++) out->contact[k] = k < protocol->feet ? (contact >> k) & 1u : 0;
    out->sequence = get_u32(data + 6);
    out->peer_timestamp_us = get_u64(data + 10);
    uint16_t status = get_u16(data + protocol->status_offset);
    out->status_bits = status;
    out->status = status & (uint32_t)protocol->fault_mask;
    out->nonce = get_u32(data + protocol->nonce_offset);
    out->echo_nonce = get_u32(data + protocol->echo_nonce_offset);
    out->echo_sequence = get_u32(data + protocol->echo_sequence_offset);
    out->answered = 0;
    return HZD_OK;
}

int hzd_encode_command(const hzd_protocol *protocol, uint8_t *out, uint32_t sequence, uint64_t timestamp_us,
                       int enable, uint32_t state_sequence, uint32_t session, uint32_t boot_echo,
                       const double *setpoints) {
    int size = protocol->command_size;
    memset(out, 0, (size_t)size);
    memcpy(out, protocol->magic, 4);
    out[4] = (uint8_t)protocol->version;
    out[5] = PACKET_COMMAND;
    put_u32(out + 6, sequence);
    put_u64(out + 10, timestamp_us);
    if (protocol->mode_offset >= 0) out[protocol->mode_offset] = (uint8_t)protocol->mode_value;
    out[protocol->flags_offset] = enable ? FLAG_ENABLE : 0u;
    put_u32(out + protocol->state_sequence_offset, state_sequence);
    put_u32(out + protocol->session_offset, session);
    put_u32(out + protocol->boot_echo_offset, boot_echo);
    for (int j = 0; j < protocol->joints; j++) {
        float value = (float)setpoints[j];
        memcpy(out + protocol->setpoint_offset + 4 * j, &value, sizeof value);
    }
    put_u32(out + size - CRC_SIZE, crc_of(out, (size_t)(size - CRC_SIZE)));
    return size;
}

/* ------------------------------------------------------------------ the driver: lifecycle */
void hzd_driver_init(hzd_driver *driver, const hzd_protocol *protocol) {
    memset(driver, 0, sizeof *driver);
    driver->protocol = *protocol;
    driver->fd = -1;
    driver->clock_override = NAN;
}

void hzd_driver_configure(hzd_driver *driver, int fd, uint32_t peer_address, uint16_t peer_port, uint32_t session) {
    driver->fd = fd;
    driver->session = session;
    driver->peer_address = peer_address;
    driver->peer_port = peer_port;
}

static int has_rate_limit(const hzd_protocol *protocol) { return isfinite(protocol->current_rate_limit); }

/* AtalanteHardware._on_activate: the rate limiter starts from zero (no limiter: nothing to restart). */
static void on_activate(hzd_driver *driver) {
    if (has_rate_limit(&driver->protocol)) memset(driver->last_current, 0, sizeof driver->last_current);
}

static void send_disable(hzd_driver *driver);

void hzd_driver_activate(hzd_driver *driver) {
    on_activate(driver);
    driver->active = 1;
    if (driver->fd >= 0) send_disable(driver);     /* this session's first command: what the board answers */
}

double hzd_driver_now(const hzd_driver *driver) {
    if (!isnan(driver->clock_override)) return driver->clock_override;
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
}

/* ------------------------------------------------------------------ read (UdpEndpoint.poll + PacketHardware.read) */
static int sequence_newer(uint32_t candidate, uint32_t reference) {
    uint32_t difference = candidate - reference;          /* modulo 2**32 */
    return difference != 0 && difference < 0x80000000u;
}

/* UdpEndpoint.answers_us: it echoes this session and one of its last HZD_ANSWER_WINDOW commands. */
static int answers_us(const hzd_driver *driver, const hzd_state *packet) {
    return driver->has_sent && packet->echo_nonce == driver->session &&
           (uint32_t)(driver->command_sequence - packet->echo_sequence) < HZD_ANSWER_WINDOW;
}

/* UdpEndpoint._take */
static int take(hzd_driver *driver, hzd_state *packet, int fresh) {
    driver->has_peer = 1;
    driver->peer_nonce = packet->nonce;
    driver->last_sequence = packet->sequence;
    driver->answered = fresh;
    driver->last_echo = fresh ? packet->echo_sequence : 0;
    driver->old_in_a_row = 0;
    driver->has_candidate = 0;
    driver->stale_in_a_row = 0;
    packet->answered = fresh;
    return 1;
}

/* UdpEndpoint._runs_afresh */
static int runs_afresh(hzd_driver *driver, const hzd_state *packet) {
    if (driver->has_candidate && driver->candidate_nonce == packet->nonce &&
        sequence_newer(packet->sequence, driver->candidate_sequence))
        driver->old_in_a_row++;
    else
        driver->old_in_a_row = 1;
    driver->has_candidate = 1;
    driver->candidate_nonce = packet->nonce;
    driver->candidate_sequence = packet->sequence;
    return driver->old_in_a_row >= HZD_RESYNC_AFTER;
}

/* UdpEndpoint._in_order: take the packet (1) or drop it, counted (0). */
static int in_order(hzd_driver *driver, hzd_state *packet) {
    hzd_driver_counters *counters = &driver->counters;
    int fresh = answers_us(driver, packet);
    if (!driver->has_peer) return take(driver, packet, fresh);
    int same_peer = packet->nonce == driver->peer_nonce;
    if (same_peer && sequence_newer(packet->sequence, driver->last_sequence)) {
        if (driver->answered && !fresh && driver->stale_in_a_row + 1 < HZD_ANSWER_WINDOW) {
            driver->stale_in_a_row++;
            counters->dropped_stale++;
            return 0;
        }
        return take(driver, packet, fresh);
    }
    if (fresh && !same_peer) {
        counters->resyncs++;
        return take(driver, packet, fresh);
    }
    if (fresh && (!driver->answered || sequence_newer(packet->echo_sequence, driver->last_echo))) {
        counters->resequenced++;
        return take(driver, packet, fresh);
    }
    if (!driver->answered && runs_afresh(driver, packet)) {
        counters->resyncs++;
        return take(driver, packet, fresh);
    }
    if (same_peer)
        counters->dropped_out_of_order++;
    else
        counters->dropped_stale++;
    return 0;
}

/* UdpEndpoint._accept: 1 and *out filled, or 0 (dropped and counted). */
static int accept_datagram(hzd_driver *driver, const uint8_t *data, size_t size, const struct sockaddr_in *sender,
                           hzd_state *out) {
    hzd_driver_counters *counters = &driver->counters;
    if (sender->sin_family != AF_INET || sender->sin_addr.s_addr != driver->peer_address ||
        sender->sin_port != driver->peer_port) {
        counters->dropped_foreign++;
        return 0;
    }
    switch (hzd_decode_state(&driver->protocol, data, size, 0.0, out)) {
    case HZD_OK: break;
    case HZD_TRUNCATED: counters->dropped_truncated++; counters->dropped_malformed++; return 0;
    case HZD_CHECKSUM: counters->dropped_checksum++; return 0;
    default: counters->dropped_malformed++; return 0;
    }
    if (!in_order(driver, out)) return 0;
    counters->received++;
    return 1;
}

int hzd_driver_state_is_stale(const hzd_driver *driver, double now) {
    return !driver->has_state || now - driver->state.stamp > driver->protocol.state_timeout;
}

int hzd_driver_read(hzd_driver *driver) {
    if (driver->fd < 0) return HZD_ERROR_NOT_CONFIGURED;
    uint8_t data[HZD_MAX_DATAGRAM];
    hzd_state states[2];                 /* the newest accepted one and the one being decoded */
    int newest = -1;
    for (int k = 0; k < HZD_MAX_DRAIN; k++) {
        struct sockaddr_in sender;
        socklen_t sender_size = sizeof sender;
        ssize_t size;
        do {
            sender_size = sizeof sender;
            size = recvfrom(driver->fd, data, sizeof data, MSG_DONTWAIT, (struct sockaddr *)&sender, &sender_size);
        } while (size < 0 && errno == EINTR);          /* Python retries EINTR inside recvfrom (PEP 475) */
        if (size < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK) break;
            if (errno == ECONNREFUSED || errno == ECONNRESET) continue;   /* an ICMP error of an earlier send */
            driver->last_errno = errno;
            return HZD_ERROR_SOCKET;
        }
        if (sender_size < (socklen_t)sizeof sender) memset(&sender, 0, sizeof sender);
        int slot = newest == 0 ? 1 : 0;
        if (accept_datagram(driver, data, (size_t)size, &sender, &states[slot])) {
            if (newest >= 0) driver->counters.superseded++;
            newest = slot;
        }
    }
    double now = hzd_driver_now(driver);
    if (newest >= 0) {
        driver->state = states[newest];
        driver->state.stamp = now;
        driver->has_state = 1;
        return 1;
    }
    if (driver->has_state && hzd_driver_state_is_stale(driver, now)) driver->counters.timeouts++;
    return 0;
}

/* ------------------------------------------------------------------ write (PacketHardware.write + the drivers) */
static double clamp(double value, double limit) {
    /* np.minimum(np.maximum(value, -limit), limit) for finite values */
    if (value < -limit) value = -limit;
    if (value > limit) value = limit;
    return value;
}

/* The drivers' _send: one COMMAND to the peer; counts sent or send_errors (UdpEndpoint.send). */
static void send_command(hzd_driver *driver, const double *current, const double *torque, int enable) {
    const hzd_protocol *protocol = &driver->protocol;
    uint8_t packet[HZD_MAX_DATAGRAM];
    double now = hzd_driver_now(driver);
    double micros = now * 1e6;
    uint64_t timestamp_us = micros > 0.0 ? (uint64_t)micros : 0;      /* int(clock() * 1e6) */
    driver->command_sequence += 1;                                    /* mod 2**32 */
    driver->has_sent = 1;                      /* UdpEndpoint.send: answers to it are fresh from now on */
    uint32_t state_sequence = driver->has_state ? driver->state.sequence : 0;
    uint32_t boot_echo = driver->has_state ? driver->state.nonce : 0;
    int size = hzd_encode_command(protocol, packet, driver->command_sequence, timestamp_us, enable, state_sequence,
                                  driver->session, boot_echo, protocol->setpoint_is_torque ? torque : current);
    /* What was decided, sent or not (Atalante's rule: the limiter must not jump after a refused send). */
    memcpy(driver->last_current, current, sizeof(double) * (size_t)protocol->joints);
    memcpy(driver->last_torque, torque, sizeof(double) * (size_t)protocol->joints);
    driver->last_enabled = enable;
    struct sockaddr_in peer;
    memset(&peer, 0, sizeof peer);
    peer.sin_family = AF_INET;
    peer.sin_addr.s_addr = driver->peer_address;
    peer.sin_port = driver->peer_port;
    ssize_t sent;
    do {
        sent = sendto(driver->fd, packet, (size_t)size, MSG_DONTWAIT, (const struct sockaddr *)&peer, sizeof peer);
    } while (sent < 0 && errno == EINTR);
    if (sent < 0) {
        driver->last_errno = errno;
        driver->counters.send_errors++;
    } else {
        driver->counters.sent++;
    }
}

/* _disable: zero current, drives disabled. */
static void send_disable(hzd_driver *driver) {
    double zero[HZD_MAX_JOINTS] = {0};
    send_command(driver, zero, zero, 0);
}

/* _command: an enabled command for a finite torque. */
static void send_enabled(hzd_driver *driver, const double *torque) {
    const hzd_protocol *protocol = &driver->protocol;
    double clamped[HZD_MAX_JOINTS] = {0}, current[HZD_MAX_JOINTS] = {0};
    for (int j = 0; j < protocol->joints; j++) {
        clamped[j] = clamp(torque[j], protocol->torque_limit[j]);
        current[j] = clamp(clamped[j] / protocol->torque_per_amp[j], protocol->max_current[j]);
    }
    if (has_rate_limit(protocol)) {
        /* Atalante: Transmission.rate_limit from the last current; last_torque = current_to_torque(current) */
        double rate = protocol->current_rate_limit;
        for (int j = 0; j < protocol->joints; j++) {
            double previous = driver->last_current[j];
            current[j] = previous + clamp(current[j] - previous, rate);
            clamped[j] = clamp(clamp(current[j], protocol->max_current[j]) * protocol->torque_per_amp[j],
                               protocol->torque_limit[j]);
        }
    }
    send_command(driver, current, clamped, 1);
}

int hzd_driver_write(hzd_driver *driver, const double *torque) {
    const hzd_protocol *protocol = &driver->protocol;
    if (!driver->active) {
        driver->counters.dropped_commands_inactive++;
        return HZD_OK;
    }
    if (driver->fd < 0) return HZD_ERROR_NOT_CONFIGURED;
    for (int j = 0; j < protocol->joints; j++) {
        if (!isfinite(torque[j])) {
            driver->counters.nonfinite_commands++;
            send_disable(driver);
            return HZD_ERROR_NONFINITE_COMMAND;
        }
    }
    int stale = hzd_driver_state_is_stale(driver, hzd_driver_now(driver));
    if (stale || !driver->state.answered) {
        if (stale)
            driver->counters.watchdog_commands++;
        else
            driver->counters.unanswered_commands++;
        send_disable(driver);
        on_activate(driver);             /* current ramps up again from zero once state returns */
        return HZD_OK;
    }
    send_enabled(driver, torque);
    return HZD_OK;
}

void hzd_driver_deactivate(hzd_driver *driver) {
    if (driver->active && driver->fd >= 0) send_disable(driver);
    driver->active = 0;
}
