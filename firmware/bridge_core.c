/* Portable protocol core of the bridge firmware; see bridge_core.h and PROTOCOL.md. */
#include "bridge_core.h"

#include <string.h>

uint16_t bc_crc16(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFF;
    size_t i;
    int bit;
    for (i = 0; i < len; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; ++bit)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t bc_cobs_encode(const uint8_t *in, size_t len, uint8_t *out)
{
    size_t code_at = 0, n = 1, i;
    uint8_t code = 1;
    for (i = 0; i < len; ++i) {
        if (in[i]) {
            out[n++] = in[i];
            ++code;
        }
        if (!in[i] || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            if (!in[i] || i + 1 < len) {
                code_at = n++;
            } else {
                return n; /* a full block ended the input: no empty block follows */
            }
        }
    }
    out[code_at] = code;
    return n;
}

int bc_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    size_t i = 0, n = 0, end, j;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0)
            return BC_ERR_COBS;
        end = i + code;
        if (end > len)
            return BC_ERR_COBS;
        for (j = i + 1; j < end; ++j) {
            if (in[j] == 0)
                return BC_ERR_COBS;
            if (n >= cap)
                return BC_ERR_LONG;
            out[n++] = in[j];
        }
        i = end;
        if (code != 0xFF && i < len) {
            if (n >= cap)
                return BC_ERR_LONG;
            out[n++] = 0;
        }
    }
    return (int)n;
}

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    put16(p + 2, (uint16_t)(v >> 16));
}
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static uint32_t get32(const uint8_t *p) { return get16(p) | ((uint32_t)get16(p + 2) << 16); }

static int body_size(uint8_t type)
{
    switch (type) {
    case BC_HELLO: return 1;
    case BC_HELLO_REPLY: return 9;
    case BC_SET_REFS: return 6;
    case BC_STOP: return 0;
    case BC_GET_STATE: return 0;
    case BC_ESTOP: return 0;
    case BC_RELEASE: return 0;
    case BC_STATE: return 20;
    default: return -1;
    }
}

int bc_message_encode(const bc_message *msg, uint8_t *p)
{
    int size = body_size(msg->type);
    uint8_t *b = p + 2;
    if (size < 0)
        return BC_ERR_TYPE;
    p[0] = msg->type;
    p[1] = msg->seq;
    switch (msg->type) {
    case BC_HELLO:
        b[0] = msg->u.hello.version;
        break;
    case BC_HELLO_REPLY:
        b[0] = msg->u.hello_reply.version;
        put16(b + 1, msg->u.hello_reply.control_rate);
        put16(b + 3, msg->u.hello_reply.counts_per_rev);
        put16(b + 5, msg->u.hello_reply.max_ttl);
        put16(b + 7, msg->u.hello_reply.accel_limit);
        break;
    case BC_SET_REFS:
        put16(b, (uint16_t)msg->u.set_refs.w1_mrad);
        put16(b + 2, (uint16_t)msg->u.set_refs.w2_mrad);
        put16(b + 4, msg->u.set_refs.ttl);
        break;
    case BC_STATE:
        put32(b, (uint32_t)msg->u.state.tacho1);
        put32(b + 4, (uint32_t)msg->u.state.tacho2);
        put16(b + 8, (uint16_t)msg->u.state.speed1_mrad);
        put16(b + 10, (uint16_t)msg->u.state.speed2_mrad);
        b[12] = msg->u.state.flags;
        b[13] = msg->u.state.echo_seq;
        put32(b + 14, msg->u.state.time_ms);
        put16(b + 18, msg->u.state.crc_errors);
        break;
    default:
        break;
    }
    return 2 + size;
}

int bc_message_decode(const uint8_t *p, size_t len, bc_message *msg)
{
    int size;
    const uint8_t *b = p + 2;
    if (len < 2)
        return BC_ERR_SHORT;
    size = body_size(p[0]);
    if (size < 0)
        return BC_ERR_TYPE;
    if (len != (size_t)(2 + size))
        return BC_ERR_LENGTH;
    memset(msg, 0, sizeof(*msg));
    msg->type = p[0];
    msg->seq = p[1];
    switch (msg->type) {
    case BC_HELLO:
        msg->u.hello.version = b[0];
        break;
    case BC_HELLO_REPLY:
        msg->u.hello_reply.version = b[0];
        msg->u.hello_reply.control_rate = get16(b + 1);
        msg->u.hello_reply.counts_per_rev = get16(b + 3);
        msg->u.hello_reply.max_ttl = get16(b + 5);
        msg->u.hello_reply.accel_limit = get16(b + 7);
        break;
    case BC_SET_REFS:
        msg->u.set_refs.w1_mrad = (int16_t)get16(b);
        msg->u.set_refs.w2_mrad = (int16_t)get16(b + 2);
        msg->u.set_refs.ttl = get16(b + 4);
        break;
    case BC_STATE:
        msg->u.state.tacho1 = (int32_t)get32(b);
        msg->u.state.tacho2 = (int32_t)get32(b + 4);
        msg->u.state.speed1_mrad = (int16_t)get16(b + 8);
        msg->u.state.speed2_mrad = (int16_t)get16(b + 10);
        msg->u.state.flags = b[12];
        msg->u.state.echo_seq = b[13];
        msg->u.state.time_ms = get32(b + 14);
        msg->u.state.crc_errors = get16(b + 18);
        break;
    default:
        break;
    }
    return BC_OK;
}

int bc_frame_encode(const bc_message *msg, uint8_t *wire)
{
    uint8_t raw[BC_MAX_PAYLOAD + 2];
    int len = bc_message_encode(msg, raw);
    size_t n;
    uint16_t crc;
    if (len < 0)
        return len;
    crc = bc_crc16(raw, (size_t)len);
    put16(raw + len, crc);
    n = bc_cobs_encode(raw, (size_t)len + 2, wire);
    wire[n++] = 0;
    return (int)n;
}

int bc_frame_decode(const uint8_t *frame, size_t len, bc_message *msg)
{
    uint8_t raw[BC_MAX_FRAME];
    int n;
    if (len > BC_MAX_FRAME)
        return BC_ERR_LONG;
    n = bc_cobs_decode(frame, len, raw, sizeof(raw));
    if (n < 0)
        return n;
    if (n < 4)
        return BC_ERR_SHORT;
    if (bc_crc16(raw, (size_t)n - 2) != get16(raw + n - 2))
        return BC_ERR_CRC;
    return bc_message_decode(raw, (size_t)n - 2, msg);
}

const char *bc_error_name(int code)
{
    switch (code) {
    case BC_OK: return "ok";
    case BC_ERR_COBS: return "cobs";
    case BC_ERR_SHORT: return "short";
    case BC_ERR_CRC: return "crc";
    case BC_ERR_LONG: return "long";
    case BC_ERR_TYPE: return "type";
    case BC_ERR_LENGTH: return "length";
    default: return "unknown";
    }
}

/* ------------------------------------------------------------------ firmware core */
void bc_core_init(bc_core *core, const bc_config *config)
{
    int32_t step;
    memset(core, 0, sizeof(*core));
    core->config = *config;
    step = config->control_rate ? (int32_t)config->accel_limit * 1000 / config->control_rate : 0;
    if (config->accel_limit == 0 || step > 32767)
        step = 32767; /* no slew limit */
    if (step < 1)
        step = 1;
    core->step_mrad = (int16_t)step;
    core->flags = BC_FLAG_STOPPED;
}

void bc_core_note_watchdog_reset(bc_core *core) { core->flags |= BC_FLAG_REBOOTED; }

static int16_t clip(bc_core *core, int16_t v)
{
    if (v > core->config.limit_mrad) {
        core->flags |= BC_FLAG_SATURATED;
        return core->config.limit_mrad;
    }
    if (v < -core->config.limit_mrad) {
        core->flags |= BC_FLAG_SATURATED;
        return (int16_t)-core->config.limit_mrad;
    }
    return v;
}

/* refs and targets to zero at once (STOP, watchdog, e-stop): the motors brake */
static void halt(bc_core *core)
{
    core->ref1_mrad = core->ref2_mrad = 0;
    core->target1_mrad = core->target2_mrad = 0;
    core->lease_active = 0;
    core->flags |= BC_FLAG_STOPPED;
}

static void update_stopped(bc_core *core)
{
    if (core->ref1_mrad || core->ref2_mrad || core->target1_mrad || core->target2_mrad)
        core->flags &= (uint8_t)~BC_FLAG_STOPPED;
    else
        core->flags |= BC_FLAG_STOPPED;
}

static size_t reply_state(bc_core *core, uint8_t seq, uint32_t now_ms, const bc_measurement *m,
                          uint8_t *out)
{
    bc_message r;
    int n;
    memset(&r, 0, sizeof(r));
    r.type = BC_STATE;
    r.seq = seq;
    r.u.state.tacho1 = m->tacho1;
    r.u.state.tacho2 = m->tacho2;
    r.u.state.speed1_mrad = m->speed1_mrad;
    r.u.state.speed2_mrad = m->speed2_mrad;
    r.u.state.flags = core->flags;
    r.u.state.echo_seq = seq;
    r.u.state.time_ms = now_ms;
    r.u.state.crc_errors = core->crc_errors;
    /* events are reported once: a watchdog trip survives until a STATE carries it to
       the host (clearing it on the next SET_REFS, before the reply, lost it) */
    core->flags &= (uint8_t)~(BC_FLAG_BAD_FRAME | BC_FLAG_WATCHDOG);
    out[0] = 0; /* ends any garbage before the reply at the host's decoder */
    n = bc_frame_encode(&r, out + 1);
    return n > 0 ? (size_t)n + 1 : 0;
}

static size_t handle(bc_core *core, const bc_message *msg, uint32_t now_ms,
                     const bc_measurement *m, uint8_t *out)
{
    bc_message r;
    int n;
    switch (msg->type) {
    case BC_HELLO:
        core->flags &= (uint8_t)~BC_FLAG_REBOOTED; /* the host has seen the (re)boot */
        memset(&r, 0, sizeof(r));
        r.type = BC_HELLO_REPLY;
        r.seq = msg->seq;
        r.u.hello_reply.version = BC_PROTOCOL_VERSION;
        r.u.hello_reply.control_rate = core->config.control_rate;
        r.u.hello_reply.counts_per_rev = core->config.counts_per_rev;
        r.u.hello_reply.max_ttl = core->config.max_ttl_ms;
        r.u.hello_reply.accel_limit = core->config.accel_limit;
        out[0] = 0;
        n = bc_frame_encode(&r, out + 1);
        return n > 0 ? (size_t)n + 1 : 0;
    case BC_SET_REFS:
        core->flags &= (uint8_t)~BC_FLAG_SATURATED;
        if (core->estop_latched)
            return reply_state(core, msg->seq, now_ms, m, out); /* refused: stays stopped */
        core->target1_mrad = clip(core, msg->u.set_refs.w1_mrad);
        core->target2_mrad = clip(core, msg->u.set_refs.w2_mrad);
        core->lease_start_ms = now_ms;
        /* the firmware's own bound: a host cannot ask for a longer lease */
        core->lease_ttl_ms = msg->u.set_refs.ttl < core->config.max_ttl_ms
                                 ? msg->u.set_refs.ttl
                                 : core->config.max_ttl_ms;
        core->lease_active = core->lease_ttl_ms > 0;
        if (!core->lease_active)
            halt(core); /* a zero lease is no lease */
        update_stopped(core);
        return reply_state(core, msg->seq, now_ms, m, out);
    case BC_STOP:
        halt(core);
        return reply_state(core, msg->seq, now_ms, m, out);
    case BC_GET_STATE:
        return reply_state(core, msg->seq, now_ms, m, out);
    case BC_ESTOP:
        core->estop_latched = 1;
        core->flags |= BC_FLAG_ESTOP;
        halt(core);
        return reply_state(core, msg->seq, now_ms, m, out);
    case BC_RELEASE:
        if (!core->estop_pin) {
            core->estop_latched = 0;
            core->flags &= (uint8_t)~BC_FLAG_ESTOP;
        }
        return reply_state(core, msg->seq, now_ms, m, out);
    default:
        return 0; /* replies sent by a confused host are ignored */
    }
}

size_t bc_core_feed(bc_core *core, uint8_t byte, uint32_t now_ms, const bc_measurement *m,
                    uint8_t *out)
{
    bc_message msg;
    int rc;
    if (byte != 0) {
        if (core->rx_len < sizeof(core->rx))
            core->rx[core->rx_len++] = byte;
        else
            core->rx_overflow = 1;
        return 0;
    }
    if (core->rx_len == 0 && !core->rx_overflow)
        return 0; /* padding between frames */
    rc = core->rx_overflow ? BC_ERR_LONG : bc_frame_decode(core->rx, core->rx_len, &msg);
    core->rx_len = 0;
    core->rx_overflow = 0;
    if (rc != BC_OK) {
        if (rc == BC_ERR_CRC)
            core->crc_errors++;
        core->flags |= BC_FLAG_BAD_FRAME;
        return 0;
    }
    return handle(core, &msg, now_ms, m, out);
}

static int16_t slew(int16_t ref, int16_t target, int16_t step)
{
    int32_t d = (int32_t)target - ref;
    if (d > step)
        d = step;
    if (d < -step)
        d = -step;
    return (int16_t)(ref + d);
}

int bc_core_tick(bc_core *core, uint32_t now_ms, uint8_t estop_pin)
{
    int expired = 0;
    core->ticked = 1;
    core->last_tick_ms = now_ms;
    core->estop_pin = estop_pin ? 1 : 0;
    if (core->estop_pin && !core->estop_latched) {
        core->estop_latched = 1;
        core->flags |= BC_FLAG_ESTOP;
        halt(core);
    }
    /* unsigned subtraction is correct across the 2^32 ms wrap of millis() */
    if (core->lease_active && (uint32_t)(now_ms - core->lease_start_ms) > core->lease_ttl_ms) {
        halt(core);
        core->flags |= BC_FLAG_WATCHDOG;
        expired = 1;
    }
    core->ref1_mrad = slew(core->ref1_mrad, core->target1_mrad, core->step_mrad);
    core->ref2_mrad = slew(core->ref2_mrad, core->target2_mrad, core->step_mrad);
    update_stopped(core);
    return expired;
}

int bc_core_watchdog_ok(const bc_core *core, uint32_t now_ms)
{
    return core->ticked && (uint32_t)(now_ms - core->last_tick_ms) <= BC_WDT_TICK_MS;
}

/* ------------------------------------------------------------------ wheel PID */
void bc_pid_init(bc_pid *pid, float kp, float ki, float kd)
{
    pid->kp = kp;
    pid->ki = ki;
    pid->kd = kd;
    pid->integral = 0.0f;
    pid->prev_error = 0.0f;
}

float bc_pid_step(bc_pid *pid, float ref, float measured, float dt)
{
    float error = ref - measured;
    float deriv = dt > 0.0f ? (error - pid->prev_error) / dt : 0.0f;
    float trial = pid->integral + error * dt;
    float u = pid->kp * error + pid->ki * trial + pid->kd * deriv;
    pid->prev_error = error;
    if (u > 1.0f)
        return 1.0f; /* saturated: keep the old integral */
    if (u < -1.0f)
        return -1.0f;
    pid->integral = trial;
    return u;
}
