/*
 * bridge_core: the portable protocol core of the vpf_gym wheel-speed bridge firmware.
 *
 * Plain C99, no allocation, no I/O: the Arduino sketch (bridge_firmware/) and the host
 * test harness (bridge_host.c) both link it. The wire protocol is specified in
 * PROTOCOL.md and mirrored in Python by vpf_gym/real/bridge_protocol.py; both sides
 * are tested against test_vectors.json.
 *
 * Frame: COBS(payload || crc16_le(payload)) || 0x00, CRC-16/CCITT-FALSE.
 * Payload: type u8, seq u8, body (little-endian). Wheel 1 = right, wheel 2 = left.
 */
#ifndef BRIDGE_CORE_H
#define BRIDGE_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define BC_PROTOCOL_VERSION 2
#define BC_MAX_PAYLOAD 32                   /* [bytes] */
#define BC_MAX_FRAME (BC_MAX_PAYLOAD + 4)   /* [bytes] COBS(payload + CRC), no delimiter */
#define BC_MAX_WIRE (BC_MAX_FRAME + 1)      /* [bytes] with the 0x00 delimiter */
#define BC_MAX_REPLY (BC_MAX_WIRE + 1)      /* [bytes] a reply: leading 0x00, frame, 0x00 */
#define BC_WDT_TICK_MS 50 /* [ms] feed the hardware watchdog only if a tick ran this recently */

/* message types */
#define BC_HELLO 0x01
#define BC_SET_REFS 0x02
#define BC_STOP 0x03
#define BC_GET_STATE 0x04 /* read the state, change nothing */
#define BC_ESTOP 0x05     /* latch the emergency stop */
#define BC_RELEASE 0x06   /* release a latched emergency stop (not while the pin is active) */
#define BC_HELLO_REPLY 0x81
#define BC_STATE 0x83

/* STATE flags */
#define BC_FLAG_WATCHDOG 0x01  /* a SET_REFS lease expired (refs zeroed) since the last STATE */
#define BC_FLAG_STOPPED 0x02   /* refs and targets are zero (boot, STOP, watchdog, e-stop) */
#define BC_FLAG_SATURATED 0x04 /* a ref was clipped to the wheel-speed limit */
#define BC_FLAG_BAD_FRAME 0x08 /* a bad frame arrived since the last STATE */
#define BC_FLAG_ESTOP 0x10     /* the emergency stop is latched (pin or ESTOP message) */
#define BC_FLAG_REBOOTED 0x20  /* booted after a hardware watchdog reset (until a HELLO) */

/* decode results (negative) */
#define BC_OK 0
#define BC_ERR_COBS (-1)
#define BC_ERR_SHORT (-2)
#define BC_ERR_CRC (-3)
#define BC_ERR_LONG (-4)
#define BC_ERR_TYPE (-5)
#define BC_ERR_LENGTH (-6)

typedef struct {
    uint8_t type;
    uint8_t seq;
    union {
        struct { uint8_t version; } hello;
        struct {
            uint8_t version;
            uint16_t control_rate;   /* [Hz] */
            uint16_t counts_per_rev; /* [counts] */
            uint16_t max_ttl;        /* [ms] longest lease granted */
            uint16_t accel_limit;    /* [rad/s^2] reference slew limit */
        } hello_reply;
        struct { int16_t w1_mrad; int16_t w2_mrad; uint16_t ttl; } set_refs; /* [mrad/s], [ms] */
        struct {
            int32_t tacho1, tacho2;           /* [counts] */
            int16_t speed1_mrad, speed2_mrad; /* [mrad/s] */
            uint8_t flags, echo_seq;
            uint32_t time_ms;                 /* [ms] */
            uint16_t crc_errors;
        } state;
    } u;
} bc_message;

uint16_t bc_crc16(const uint8_t *data, size_t len);
/* out needs len + len / 254 + 1 bytes; returns the encoded length (no delimiter). */
size_t bc_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);
/* returns the decoded length, or BC_ERR_COBS / BC_ERR_LONG */
int bc_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);

/* payload <-> message; encode returns the payload length (<= BC_MAX_PAYLOAD) */
int bc_message_encode(const bc_message *msg, uint8_t *payload);
int bc_message_decode(const uint8_t *payload, size_t len, bc_message *msg);

/* message -> complete frame with delimiter (wire needs BC_MAX_WIRE bytes) */
int bc_frame_encode(const bc_message *msg, uint8_t *wire);
/* frame without its delimiter -> message; returns BC_OK or a BC_ERR_* code */
int bc_frame_decode(const uint8_t *frame, size_t len, bc_message *msg);
const char *bc_error_name(int code);

/* ------------------------------------------------------------------ firmware core */
typedef struct {
    int32_t tacho1, tacho2;           /* [counts] */
    int16_t speed1_mrad, speed2_mrad; /* [mrad/s] */
} bc_measurement;

typedef struct {
    uint16_t control_rate;   /* [Hz] tick rate, reported in HELLO_REPLY */
    uint16_t counts_per_rev; /* [counts] reported in HELLO_REPLY */
    int16_t limit_mrad;      /* [mrad/s] |ref| saturation */
    uint16_t max_ttl_ms;     /* [ms] longest lease granted; a longer ttl is cut to it */
    uint16_t accel_limit;    /* [rad/s^2] slew limit of the references (0: none) */
} bc_config;

typedef struct {
    uint8_t rx[BC_MAX_FRAME];
    size_t rx_len;
    uint8_t rx_overflow;
    int16_t ref1_mrad, ref2_mrad;       /* [mrad/s] references applied to the PID (ramped) */
    int16_t target1_mrad, target2_mrad; /* [mrad/s] references of the last SET_REFS */
    int16_t step_mrad;                  /* [mrad/s per tick] slew of the references */
    uint32_t lease_start_ms;            /* [ms] when the last SET_REFS was accepted */
    uint16_t lease_ttl_ms;              /* [ms] its time-to-live (<= max_ttl_ms) */
    uint8_t lease_active;
    uint8_t estop_latched; /* set by the pin or ESTOP; cleared only by RELEASE */
    uint8_t estop_pin;     /* the e-stop input is active (level, read every tick) */
    uint8_t ticked;        /* a tick ran since boot */
    uint32_t last_tick_ms; /* [ms] */
    uint8_t flags;
    uint16_t crc_errors;
    bc_config config;
} bc_core;

void bc_core_init(bc_core *core, const bc_config *config);
/* The board booted after a hardware watchdog reset: report FLAG_REBOOTED until a HELLO. */
void bc_core_note_watchdog_reset(bc_core *core);
/* Feed one received byte. When it completes a request, the reply (a leading 0x00, so a
   host resynchronises before it, the frame, its 0x00) is written to out (BC_MAX_REPLY
   bytes) and its length returned; otherwise 0. */
size_t bc_core_feed(bc_core *core, uint8_t byte, uint32_t now_ms, const bc_measurement *m,
                    uint8_t *out);
/* Control tick, call at the control rate: the e-stop pin's level (1 = active: latches),
   the lease watchdog (refs -> 0 once the lease expired) and the slew of the references.
   Returns 1 on the call that expired the lease, else 0. */
int bc_core_tick(bc_core *core, uint32_t now_ms, uint8_t estop_pin);
/* Whether the sketch may feed the hardware watchdog: a tick ran within BC_WDT_TICK_MS.
   A stalled control loop stops feeding it, the AVR resets and boots stopped. */
int bc_core_watchdog_ok(const bc_core *core, uint32_t now_ms);

/* ------------------------------------------------------------------ wheel PID */
typedef struct {
    float kp, ki, kd;     /* [PWM per rad/s], [PWM per rad], [PWM s per rad] */
    float integral;       /* [rad] */
    float prev_error;     /* [rad/s] */
} bc_pid;

void bc_pid_init(bc_pid *pid, float kp, float ki, float kd);
/* One PID step; returns the PWM duty in [-1, 1]; the integral stops growing while the
   output saturates (conditional integration anti-windup). dt in [s]. */
float bc_pid_step(bc_pid *pid, float ref, float measured, float dt);

#ifdef __cplusplus
}
#endif
#endif /* BRIDGE_CORE_H */
