/* The compiled 1 kHz tick: packet driver, HZD controller and sample ring in one C call.
 *
 * The Python stack stays the reference (hzd_core.hardware.PacketHardware, hzd_core.udp.UdpEndpoint,
 * hzd_core.control.HzdController, hzd_controller.sample_ring.SampleRing): every function here does what
 * its Python counterpart does, rule for rule, and the tests compare the two on the same inputs. What is
 * robot-specific is data, not code: a protocol is described by where its fields lie in the packet and how
 * they scale (hzd_protocol, built in Python from each driver's protocol module and transmission), so one
 * code path serves every robot.
 *
 * Threads: the library is loaded with ctypes.PyDLL, so every call holds the GIL; the loop thread's tick
 * and the request thread's calls (gait, reset, fault, gains) therefore never run at the same time and
 * need no locks. Nothing here allocates after set-up.
 *
 * Arrays are fixed-size (HZD_MAX_*): the Python side refuses a robot or gait that does not fit, and the
 * loop then runs the Python tick. Layout is checked from Python with hzd_layout_sizes().
 */
#ifndef HZD_TICK_H
#define HZD_TICK_H

#include <stdint.h>
#include <stddef.h>

#define HZD_MAX_COORDINATES 32
#define HZD_MAX_JOINTS 16
#define HZD_MAX_FEET 4
#define HZD_MAX_COEFFICIENTS 16          /* Bezier degree <= 15 */
#define HZD_MAX_NODES 256                /* feed-forward table rows */
#define HZD_MAX_FINITE_FIELDS 64         /* float fields of a STATE that must be finite */
#define HZD_REASON_SIZE 192
#define HZD_HEADER_SIZE 18               /* magic[4] version type sequence(u32) timestamp_us(u64) */
#define HZD_MAX_DATAGRAM 2048            /* as hzd_core.udp.MAX_DATAGRAM */
#define HZD_MAX_DRAIN 1000               /* as hzd_core.udp.MAX_DRAIN */
#define HZD_RESYNC_AFTER 50              /* as hzd_core.udp.RESYNC_AFTER */
#define HZD_ANSWER_WINDOW 50             /* as hzd_core.udp.ANSWER_WINDOW */

/* ------------------------------------------------------------------ results and errors */
enum {
    HZD_OK = 0,
    /* decode verdicts (hzd_decode_state), the endpoint's drop reasons */
    HZD_TRUNCATED = 1,                   /* TruncatedPacket (also counted as malformed) */
    HZD_MALFORMED = 2,                   /* MalformedPacket */
    HZD_CHECKSUM = 3,                    /* ChecksumError */
    /* errors a tick reports to the loop (negative: the loop counts an error and the controller damps) */
    HZD_ERROR_NONFINITE_COMMAND = -1,    /* NonFiniteCommand: drives disabled */
    HZD_ERROR_TORQUE_SHAPE = -2,
    HZD_ERROR_SOCKET = -3,               /* recvfrom/sendto failed with an unexpected errno (driver.last_errno) */
    HZD_ERROR_NOT_CONFIGURED = -4,
};

enum { HZD_FIELD_I32 = 0, HZD_FIELD_F32 = 1, HZD_FIELD_F64 = 2 };

/* One number of a STATE packet: value = (double)raw / scale; offset from the packet's first byte. */
typedef struct {
    int32_t offset;
    int32_t type;                        /* HZD_FIELD_* */
    double scale;
} hzd_field;

/* ------------------------------------------------------------------ the protocol (data, per robot) */
typedef struct {
    uint8_t magic[4];
    int32_t version;
    int32_t state_size;                  /* bytes of a whole STATE packet (CRC included) */
    int32_t command_size;
    /* STATE -> RobotState */
    int32_t coordinates;                 /* n: q and dq entries */
    hzd_field q[HZD_MAX_COORDINATES];
    hzd_field dq[HZD_MAX_COORDINATES];
    int32_t finite_count;                /* F32/F64 fields that must all be finite, else MALFORMED */
    hzd_field finite[HZD_MAX_FINITE_FIELDS];
    int32_t contact_offset;              /* u8, bit k = foot k (bit 0 right, bit 1 left); other bits MALFORMED */
    int32_t feet;                        /* contact entries (2) */
    int32_t status_offset;               /* u16; RobotState.status = bits & fault_mask */
    int32_t fault_mask;
    int32_t nonce_offset;                /* u32: the board's boot nonce (StateEchoes) */
    int32_t echo_nonce_offset;           /* u32: session of the newest COMMAND the board applied */
    int32_t echo_sequence_offset;        /* u32: sequence of that COMMAND */
    /* torque -> COMMAND (PacketHardware._command / the drivers' transmissions) */
    int32_t joints;                      /* m */
    int32_t flags_offset;                /* u8: bit 0 ENABLE */
    int32_t mode_offset;                 /* u8 set to mode_value in every command; -1: none (byte stays 0) */
    int32_t mode_value;
    int32_t state_sequence_offset;       /* u32: sequence of the newest STATE */
    int32_t session_offset;              /* u32: this driver's session (CommandEchoes) */
    int32_t boot_echo_offset;            /* u32: the boot nonce of the newest STATE */
    int32_t setpoint_offset;             /* m x f32 */
    int32_t setpoint_is_torque;          /* 1: the clamped torque (N m); 0: the motor current (A) */
    double torque_limit[HZD_MAX_JOINTS]; /* |torque| clamp, applied first */
    double torque_per_amp[HZD_MAX_JOINTS];
    double max_current[HZD_MAX_JOINTS];  /* |current| clamp, after the division */
    double current_rate_limit;           /* A a command may move from the last one; INFINITY: none */
    double state_timeout;                /* s: no ENABLE from a state older than this (PacketHardware) */
} hzd_protocol;

/* The newest state (RobotState, without its dict of extras). */
typedef struct {
    double stamp;                        /* the controller's clock when received */
    double q[HZD_MAX_COORDINATES];
    double dq[HZD_MAX_COORDINATES];
    uint8_t contact[HZD_MAX_FEET];
    uint32_t sequence;
    uint32_t status;                     /* fault bits only */
    uint32_t status_bits;                /* every bit the peer sent */
    uint32_t nonce, echo_nonce, echo_sequence;   /* StateEchoes */
    int32_t answered;                    /* it answers a recent command of this session (UdpEndpoint.answered) */
    uint64_t peer_timestamp_us;
} hzd_state;

/* hzd_core.udp.TransportCounters plus PacketHardware's own (dropped_unauthenticated stays 0: keyed links run
 * the Python driver, NativeDriver refuses them). */
typedef struct {
    uint64_t received, sent, dropped_malformed, dropped_checksum, dropped_out_of_order, dropped_foreign, timeouts;
    uint64_t dropped_truncated, resyncs, resequenced, dropped_stale, dropped_unauthenticated, send_errors, superseded;
    uint64_t dropped_commands_inactive, nonfinite_commands, watchdog_commands, unanswered_commands;
} hzd_driver_counters;

/* PacketHardware + UdpEndpoint over a socket the Python endpoint opened (and owns, and closes). */
typedef struct {
    hzd_protocol protocol;
    int32_t fd;                          /* -1: not configured */
    uint32_t peer_address;               /* IPv4, network byte order */
    uint16_t peer_port;                  /* network byte order */
    int32_t active;
    int32_t has_state;
    hzd_state state;
    /* which packets are taken (UdpEndpoint._in_order) */
    int32_t has_peer;                    /* a packet was taken: peer_nonce and last_sequence are set */
    uint32_t peer_nonce;
    uint32_t last_sequence;
    int32_t answered;                    /* the newest taken packet answers us; last_echo is what it answered */
    uint32_t last_echo;
    int32_t stale_in_a_row;
    int32_t old_in_a_row;
    int32_t has_candidate;
    uint32_t candidate_nonce, candidate_sequence;
    /* commands */
    uint32_t session;                    /* this session's nonce (the Python endpoint's) */
    int32_t has_sent;                    /* a command was sent in this session: command_sequence is its number */
    uint32_t command_sequence;
    double last_current[HZD_MAX_JOINTS]; /* what the rate limiter starts from (decided, sent or not) */
    double last_torque[HZD_MAX_JOINTS];
    int32_t last_enabled;
    hzd_driver_counters counters;
    int32_t last_errno;
    double clock_override;               /* NaN: CLOCK_MONOTONIC (time.monotonic); tests set a fixed time */
} hzd_driver;

/* Pure codec (tests, fuzzing): HZD_OK and *out filled, or the drop reason. stamp is copied into out. */
int hzd_decode_state(const hzd_protocol *protocol, const uint8_t *data, size_t size, double stamp, hzd_state *out);
/* The COMMAND bytes for these setpoints (already converted); returns protocol->command_size. */
int hzd_encode_command(const hzd_protocol *protocol, uint8_t *out, uint32_t sequence, uint64_t timestamp_us,
                       int enable, uint32_t state_sequence, uint32_t session, uint32_t boot_echo,
                       const double *setpoints);

void hzd_driver_init(hzd_driver *driver, const hzd_protocol *protocol);
/* After the Python endpoint opened its socket: receive on fd, send to the peer (network byte order). */
void hzd_driver_configure(hzd_driver *driver, int fd, uint32_t peer_address, uint16_t peer_port, uint32_t session);
void hzd_driver_activate(hzd_driver *driver);             /* sends the disabling command (session's first) */
void hzd_driver_deactivate(hzd_driver *driver);        /* sends the disabling command if active */
double hzd_driver_now(const hzd_driver *driver);
/* PacketHardware.read: drain the socket; 1 a new state, 0 none (driver->state unchanged), <0 HZD_ERROR_*. */
int hzd_driver_read(hzd_driver *driver);
int hzd_driver_state_is_stale(const hzd_driver *driver, double now);
/* PacketHardware.write: HZD_OK, or HZD_ERROR_NONFINITE_COMMAND (drives disabled) / HZD_ERROR_SOCKET. */
int hzd_driver_write(hzd_driver *driver, const double *torque);

/* ------------------------------------------------------------------ the controller (HzdController) */
enum { HZD_MODE_WAITING = 0, HZD_MODE_WALKING = 1, HZD_MODE_DAMPING = 2 };
enum { HZD_STANCE_RIGHT = 0, HZD_STANCE_LEFT = 1, HZD_STANCE_AUTO = 2 };

/* GaitTracker, flattened. Matrices row-major with their own sizes (n x n, m x m, 2m x coefficients, nodes x m). */
typedef struct {
    int32_t coordinates;                 /* n */
    int32_t joints;                      /* m */
    int32_t coefficients;                /* Bezier degree + 1 */
    int32_t joint_index[HZD_MAX_JOINTS];
    double relabel[HZD_MAX_COORDINATES * HZD_MAX_COORDINATES];
    double relabel_joints[HZD_MAX_JOINTS * HZD_MAX_JOINTS];
    int32_t phase_is_time;
    double phase_coefficients[HZD_MAX_COORDINATES];
    double theta_plus, theta_span, step_duration;
    double polynomial[2 * HZD_MAX_JOINTS * HZD_MAX_COEFFICIENTS];   /* rows [y; dy/dtau], monomial */
    int32_t nodes;
    double node_phase[HZD_MAX_NODES];
    double node_torque[HZD_MAX_NODES * HZD_MAX_JOINTS];
    int32_t stance_contact;              /* index of the gait's stance foot in hzd_state.contact; -1: none */
    int32_t swing_contact;
} hzd_gait;

/* ControllerConfig, flattened. */
typedef struct {
    double kp[HZD_MAX_JOINTS], kd[HZD_MAX_JOINTS], torque_limit[HZD_MAX_JOINTS], kd_damping[HZD_MAX_JOINTS];
    int32_t safety_count;
    int32_t safety_index[HZD_MAX_COORDINATES];
    double safety_low[HZD_MAX_COORDINATES], safety_high[HZD_MAX_COORDINATES];
    char safety_names[HZD_MAX_COORDINATES][32];
    int32_t feedforward, filter_enabled, filter_reference_command, check_status, initial_stance;
    int32_t feet;                        /* foot_order's length: contact entries the controller looks at */
    double stale_timeout, blend_fraction, startup_blend_time, contact_min_phase, phase_overshoot, min_step_fraction;
} hzd_config;

/* OutputOffset */
typedef struct {
    int32_t active;
    int32_t clock_is_phase;
    double position[HZD_MAX_JOINTS];
    double slope[HZD_MAX_JOINTS];
    double start, span;
} hzd_offset;

/* ControlInfo (robot frame, actuated order; position/velocity NaN when nothing is commanded). */
typedef struct {
    double stamp;
    int32_t mode;
    int32_t impact;
    double tau;
    int32_t steps;
    int32_t mirrored;                    /* the robot's stance foot is the gait's swing foot */
    int32_t has_state;
    double position[HZD_MAX_JOINTS];
    double velocity[HZD_MAX_JOINTS];
    double torque[HZD_MAX_JOINTS];
} hzd_info;

typedef struct {
    hzd_config config;
    hzd_gait gaits[2];                   /* the current one and the slot a request writes */
    int32_t current;                     /* index into gaits */
    int32_t pending;                     /* -1, or the slot of a requested gait (taken at the next footstrike) */
    /* ControllerData */
    int32_t mode;
    char reason[HZD_REASON_SIZE];
    int32_t mirrored;
    double step_start;
    int32_t steps;
    int32_t gait_switches;
    hzd_offset offset;
    int32_t swing_contact_before;
    double tau;
    double last_impact_phase;
    int32_t has_last_command;
    double last_position[HZD_MAX_JOINTS];
    double last_velocity[HZD_MAX_JOINTS];
    /* requests, applied by the next update */
    int32_t reset_requested;
    int32_t fault_requested;
    char fault_reason[HZD_REASON_SIZE];
} hzd_controller;

void hzd_controller_init(hzd_controller *controller, const hzd_config *config, const hzd_gait *gait);
void hzd_controller_set_config(hzd_controller *controller, const hzd_config *config);   /* gains at run time */
void hzd_controller_request_gait(hzd_controller *controller, const hzd_gait *gait);
void hzd_controller_reset(hzd_controller *controller);
void hzd_controller_fault(hzd_controller *controller, const char *reason);
/* HzdController.update: state NULL when none has arrived. Fills torque (m) and info. */
void hzd_controller_update(hzd_controller *controller, const hzd_state *state, double now, double *torque,
                           hzd_info *info);

/* ------------------------------------------------------------------ the tick (ControlLoop._tick) */
enum { HZD_PHASE_READ = 0, HZD_PHASE_UPDATE = 1, HZD_PHASE_WRITE = 2, HZD_PHASE_SINK = 3, HZD_PHASES = 4 };

typedef struct {
    hzd_driver *driver;
    hzd_controller *controller;
    double period;
    double state_wait;                   /* s a tick waits for a state older than two periods; 0: never */
    uint64_t state_waits, state_waits_answered;
    /* the sample ring (SampleRing's layout): NULL header: no ring */
    uint64_t *ring_header;               /* [0] records written */
    double *ring_records;                /* capacity x width */
    int64_t ring_capacity;
    int32_t ring_width;
    /* the last tick */
    double torque[HZD_MAX_JOINTS];
    hzd_info info;
    double phase_seconds[HZD_PHASES];
    int32_t last_error;                  /* HZD_ERROR_* of the last tick that failed */
    char error_text[HZD_REASON_SIZE];
} hzd_tick_context;

/* read -> update -> write -> ring. HZD_OK, or a negative HZD_ERROR_* after which the controller is faulted
 * (it damps from the next tick) and a zero torque has been written, as ControlLoop._tick does. */
int hzd_tick(hzd_tick_context *context);

/* sizeof of every struct above, in the order: protocol, state, driver_counters, driver, gait, config,
 * offset, info, controller, tick_context (the Python mirrors check theirs against these). */
void hzd_layout_sizes(int64_t *sizes);

#endif
