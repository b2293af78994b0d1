/*
 * Host test harness for bridge_core: a line-oriented filter used by the pytest suite
 * (tests/test_real_bridge_firmware.py) to check the C core against the Python side.
 *
 *   crc HEX              -> 4 hex digits
 *   cobs HEX             -> encoded hex             uncobs HEX  -> decoded hex | ERR name
 *   encode TEXT          -> wire hex (delimiter included), TEXT as in Message.to_text()
 *   decode HEX           -> TEXT | ERR name          (HEX: a frame without its delimiter)
 *   measure T1 T2 S1 S2  -> OK                      (values the core reports in STATE)
 *   feed MS HEX          -> one "OUT hex" line per reply frame, then END
 *   tick MS [PIN]        -> REFS ref1 ref2 flags expired   (PIN: e-stop input level, 0/1)
 *   wdt MS               -> WDT 0|1                 (may the sketch feed the watchdog)
 *   boot_wdt             -> OK                      (booted after a watchdog reset)
 *
 * Build: gcc -std=c99 -Wall -Wextra -O2 bridge_core.c bridge_host.c -o bridge_host
 */
#include "bridge_core.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE 4096

static int from_hex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    unsigned v;
    while (s[0] && s[0] != '\n' && s[1] && s[1] != '\n') {
        if (n >= cap || sscanf(s, "%2x", &v) != 1)
            return -1;
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return (int)n;
}

static void print_hex(const uint8_t *p, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        printf("%02x", p[i]);
}

static long field(const char *text, const char *key)
{
    char pat[40];
    const char *p;
    snprintf(pat, sizeof(pat), " %s=", key);
    p = strstr(text, pat);
    return p ? strtol(p + strlen(pat), NULL, 10) : 0;
}

static int parse_text(const char *text, bc_message *m)
{
    char name[32];
    memset(m, 0, sizeof(*m));
    if (sscanf(text, "%31s", name) != 1)
        return -1;
    m->seq = (uint8_t)field(text, "seq");
    if (!strcmp(name, "HELLO")) {
        m->type = BC_HELLO;
        m->u.hello.version = (uint8_t)field(text, "version");
    } else if (!strcmp(name, "HELLO_REPLY")) {
        m->type = BC_HELLO_REPLY;
        m->u.hello_reply.version = (uint8_t)field(text, "version");
        m->u.hello_reply.control_rate = (uint16_t)field(text, "control_rate");
        m->u.hello_reply.counts_per_rev = (uint16_t)field(text, "counts_per_rev");
        m->u.hello_reply.max_ttl = (uint16_t)field(text, "max_ttl");
        m->u.hello_reply.accel_limit = (uint16_t)field(text, "accel_limit");
    } else if (!strcmp(name, "SET_REFS")) {
        m->type = BC_SET_REFS;
        m->u.set_refs.w1_mrad = (int16_t)field(text, "w1_mrad");
        m->u.set_refs.w2_mrad = (int16_t)field(text, "w2_mrad");
        m->u.set_refs.ttl = (uint16_t)field(text, "ttl");
    } else if (!strcmp(name, "STOP")) {
        m->type = BC_STOP;
    } else if (!strcmp(name, "GET_STATE")) {
        m->type = BC_GET_STATE;
    } else if (!strcmp(name, "ESTOP")) {
        m->type = BC_ESTOP;
    } else if (!strcmp(name, "RELEASE")) {
        m->type = BC_RELEASE;
    } else if (!strcmp(name, "STATE")) {
        m->type = BC_STATE;
        m->u.state.tacho1 = (int32_t)field(text, "tacho1");
        m->u.state.tacho2 = (int32_t)field(text, "tacho2");
        m->u.state.speed1_mrad = (int16_t)field(text, "speed1_mrad");
        m->u.state.speed2_mrad = (int16_t)field(text, "speed2_mrad");
        m->u.state.flags = (uint8_t)field(text, "flags");
        m->u.state.echo_seq = (uint8_t)field(text, "echo_seq");
        m->u.state.time_ms = (uint32_t)strtoul(strstr(text, " time_ms=") ?
                                                strstr(text, " time_ms=") + 9 : "0", NULL, 10);
        m->u.state.crc_errors = (uint16_t)field(text, "crc_errors");
    } else {
        return -1;
    }
    return 0;
}

static void print_text(const bc_message *m)
{
    switch (m->type) {
    case BC_HELLO:
        printf("HELLO seq=%u version=%u", m->seq, m->u.hello.version);
        break;
    case BC_HELLO_REPLY:
        printf("HELLO_REPLY seq=%u version=%u control_rate=%u counts_per_rev=%u max_ttl=%u "
               "accel_limit=%u", m->seq, m->u.hello_reply.version, m->u.hello_reply.control_rate,
               m->u.hello_reply.counts_per_rev, m->u.hello_reply.max_ttl,
               m->u.hello_reply.accel_limit);
        break;
    case BC_SET_REFS:
        printf("SET_REFS seq=%u w1_mrad=%d w2_mrad=%d ttl=%u", m->seq, m->u.set_refs.w1_mrad,
               m->u.set_refs.w2_mrad, m->u.set_refs.ttl);
        break;
    case BC_STOP:
        printf("STOP seq=%u", m->seq);
        break;
    case BC_GET_STATE:
        printf("GET_STATE seq=%u", m->seq);
        break;
    case BC_ESTOP:
        printf("ESTOP seq=%u", m->seq);
        break;
    case BC_RELEASE:
        printf("RELEASE seq=%u", m->seq);
        break;
    case BC_STATE:
        printf("STATE seq=%u tacho1=%ld tacho2=%ld speed1_mrad=%d speed2_mrad=%d flags=%u "
               "echo_seq=%u time_ms=%lu crc_errors=%u", m->seq, (long)m->u.state.tacho1,
               (long)m->u.state.tacho2, m->u.state.speed1_mrad, m->u.state.speed2_mrad,
               m->u.state.flags, m->u.state.echo_seq, (unsigned long)m->u.state.time_ms,
               m->u.state.crc_errors);
        break;
    default:
        printf("UNKNOWN");
    }
}

int main(void)
{
    static char line[LINE];
    static uint8_t buf[LINE], out[LINE];
    bc_core core;
    bc_measurement meas = {0, 0, 0, 0};
    bc_message msg;
    int n, rc;
    /* the sketch's constants (firmware/bridge_firmware/bridge_firmware.ino) */
    const bc_config config = {100, 360, 15000, 500, 100};
    bc_core_init(&core, &config);
    setvbuf(stdout, NULL, _IOLBF, 0);
    while (fgets(line, sizeof(line), stdin)) {
        char *arg = strchr(line, ' ');
        arg = arg ? arg + 1 : line + strlen(line);
        if (!strncmp(line, "crc ", 4)) {
            n = from_hex(arg, buf, sizeof(buf));
            printf("%04x\n", n < 0 ? 0 : bc_crc16(buf, (size_t)n));
        } else if (!strncmp(line, "cobs ", 5)) {
            n = from_hex(arg, buf, sizeof(buf));
            print_hex(out, bc_cobs_encode(buf, n < 0 ? 0 : (size_t)n, out));
            printf("\n");
        } else if (!strncmp(line, "uncobs ", 7)) {
            n = from_hex(arg, buf, sizeof(buf));
            rc = bc_cobs_decode(buf, n < 0 ? 0 : (size_t)n, out, sizeof(out));
            if (rc < 0)
                printf("ERR %s\n", bc_error_name(rc));
            else {
                print_hex(out, (size_t)rc);
                printf("\n");
            }
        } else if (!strncmp(line, "encode ", 7)) {
            if (parse_text(arg - 1 + 1, &msg) != 0) {
                printf("ERR text\n");
                continue;
            }
            rc = bc_frame_encode(&msg, out);
            print_hex(out, rc > 0 ? (size_t)rc : 0);
            printf("\n");
        } else if (!strncmp(line, "decode ", 7)) {
            n = from_hex(arg, buf, sizeof(buf));
            rc = bc_frame_decode(buf, n < 0 ? 0 : (size_t)n, &msg);
            if (rc != BC_OK)
                printf("ERR %s\n", bc_error_name(rc));
            else {
                print_text(&msg);
                printf("\n");
            }
        } else if (!strncmp(line, "measure ", 8)) {
            long t1, t2, s1, s2;
            if (sscanf(arg, "%ld %ld %ld %ld", &t1, &t2, &s1, &s2) == 4) {
                meas.tacho1 = (int32_t)t1;
                meas.tacho2 = (int32_t)t2;
                meas.speed1_mrad = (int16_t)s1;
                meas.speed2_mrad = (int16_t)s2;
            }
            printf("OK\n");
        } else if (!strncmp(line, "feed ", 5)) {
            unsigned long ms = strtoul(arg, &arg, 10);
            size_t i, k;
            while (*arg == ' ')
                ++arg;
            n = from_hex(arg, buf, sizeof(buf));
            for (i = 0; n > 0 && i < (size_t)n; ++i) {
                k = bc_core_feed(&core, buf[i], (uint32_t)ms, &meas, out);
                if (k) {
                    printf("OUT ");
                    print_hex(out, k);
                    printf("\n");
                }
            }
            printf("END\n");
        } else if (!strncmp(line, "tick ", 5)) {
            char *rest;
            unsigned long ms = strtoul(arg, &rest, 10);
            long pin = strtol(rest, NULL, 10);
            rc = bc_core_tick(&core, (uint32_t)ms, (uint8_t)(pin != 0));
            printf("REFS %d %d %u %d\n", core.ref1_mrad, core.ref2_mrad, core.flags, rc);
        } else if (!strncmp(line, "wdt ", 4)) {
            printf("WDT %d\n", bc_core_watchdog_ok(&core, (uint32_t)strtoul(arg, NULL, 10)));
        } else if (!strncmp(line, "boot_wdt", 8)) {
            bc_core_note_watchdog_reset(&core);
            printf("OK\n");
        } else {
            printf("ERR command\n");
        }
    }
    return 0;
}
