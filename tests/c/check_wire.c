/*
 * What a C program makes of the rig's wire types through include/float_wire.h, for
 * tests/driver.rs: their layouts (`layout`) and the records of a boundary log written by
 * Rust, decoded (`decode LOG`). Prints JSON in the form of tests/py/check_wire.py.
 */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "float_wire.h"

#define FIELD(T, f) printf("%s\"%s\": %zu", first ? "" : ", ", #f, offsetof(T, f)), first = 0
#define BEGIN(T, NAME, TN)                                                                   \
    printf("%s\"%s\": {\"type_name\": \"%s\", \"size\": %zu, \"align\": %zu, \"offsets\": {", \
           any ? ", " : "", NAME, TN, sizeof(T), _Alignof(T));                               \
    any = 1;                                                                                 \
    first = 1
#define END() printf("}}")

static void layout(void) {
    int any = 0, first;
    printf("{");
    BEGIN(float_Stamp, "Stamp", FLOAT_STAMP_TYPE_NAME);
    FIELD(float_Stamp, tick); FIELD(float_Stamp, tick_ns); FIELD(float_Stamp, sent_ns);
    END();
    BEGIN(float_PsdFrame, "PsdFrame", FLOAT_PSDFRAME_TYPE_NAME);
    FIELD(float_PsdFrame, stamp); FIELD(float_PsdFrame, volts); FIELD(float_PsdFrame, seen);
    FIELD(float_PsdFrame, _pad);
    END();
    BEGIN(float_EncoderFrame, "EncoderFrame", FLOAT_ENCODERFRAME_TYPE_NAME);
    FIELD(float_EncoderFrame, stamp); FIELD(float_EncoderFrame, counts);
    FIELD(float_EncoderFrame, prismatic); FIELD(float_EncoderFrame, gripper);
    FIELD(float_EncoderFrame, latched); FIELD(float_EncoderFrame, _pad);
    END();
    BEGIN(float_ValveCommand, "ValveCommand", FLOAT_VALVECOMMAND_TYPE_NAME);
    FIELD(float_ValveCommand, stamp); FIELD(float_ValveCommand, on_ns);
    FIELD(float_ValveCommand, period_ns); FIELD(float_ValveCommand, safe);
    FIELD(float_ValveCommand, _pad);
    END();
    BEGIN(float_ServoCommand, "ServoCommand", FLOAT_SERVOCOMMAND_TYPE_NAME);
    FIELD(float_ServoCommand, stamp); FIELD(float_ServoCommand, q_set);
    FIELD(float_ServoCommand, qd_ff); FIELD(float_ServoCommand, hold);
    FIELD(float_ServoCommand, prismatic); FIELD(float_ServoCommand, gripper);
    FIELD(float_ServoCommand, _pad);
    END();
    printf("}\n");
}

static uint32_t crc32(const unsigned char *p, size_t n) {
    uint32_t c = 0xffffffffu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
    }
    return ~c;
}

/* A float as JSON that reads back as a float: `%.*g`, with ".0" when it looks whole. */
static void real(double v, int digits, int comma) {
    char b[64];
    snprintf(b, sizeof b, "%.*g", digits, v);
    printf("%s%s%s", comma ? ", " : "", b, strpbrk(b, ".eEn") ? "" : ".0");
}

static void reals(const void *p, int n, int is_double) {
    printf("[");
    for (int i = 0; i < n; i++) {
        double v = is_double ? ((const double *)p)[i] : (double)((const float *)p)[i];
        real(v, is_double ? 17 : 9, i);
    }
    printf("]");
}

static void stamp(const float_Stamp *s) {
    printf("\"stamp\": {\"tick\": %llu, \"tick_ns\": %llu, \"sent_ns\": %llu}",
           (unsigned long long)s->tick, (unsigned long long)s->tick_ns,
           (unsigned long long)s->sent_ns);
}

#define LIST(fmt, arr, n, cast)                                            \
    do {                                                                   \
        printf("[");                                                       \
        for (int i_ = 0; i_ < (n); i_++) printf("%s" fmt, i_ ? ", " : "", (cast)(arr)[i_]); \
        printf("]");                                                       \
    } while (0)

static int decode(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) { perror(path); return 1; }
    static unsigned char buf[1 << 20];
    size_t len = fread(buf, 1, sizeof buf, f);
    fclose(f);
    if (len < 8 || memcmp(buf, "FLOATBL2", 8) != 0) { fprintf(stderr, "bad magic\n"); return 1; }
    size_t at = 8;
    int any = 0;
    printf("[");
    while (at < len) {
        unsigned char kind = buf[at];
        uint32_t n, crc;
        if (at + 5 > len) { fprintf(stderr, "truncated header at %zu\n", at); return 1; }
        memcpy(&n, buf + at + 1, 4);
        if (n > len || at + 5 + (size_t)n + 4 > len) {
            fprintf(stderr, "record at %zu: length %u past the end\n", at, n);
            return 1;
        }
        memcpy(&crc, buf + at + 5 + n, 4);
        if (crc32(buf + at, 5 + n) != crc) { fprintf(stderr, "CRC at %zu\n", at); return 1; }
        const unsigned char *p = buf + at + 5;
        printf("%s", any ? ", " : "");
        any = 1;
        if (kind == 1 && n == sizeof(float_PsdFrame)) {
            float_PsdFrame x; memcpy(&x, p, n);
            printf("{\"PsdFrame\": {"); stamp(&x.stamp); printf(", \"volts\": [");
            for (int b = 0; b < FLOAT_MAX_BULBS; b++) {
                printf("%s", b ? ", " : ""); reals(x.volts[b], 4, 0);
            }
            printf("], \"seen\": %u}}", x.seen);
        } else if (kind == 2 && n == sizeof(float_EncoderFrame)) {
            float_EncoderFrame x; memcpy(&x, p, n);
            printf("{\"EncoderFrame\": {"); stamp(&x.stamp);
            printf(", \"counts\": "); LIST("%d", x.counts, FLOAT_JOINTS, int);
            printf(", \"prismatic\": "); LIST("%u", x.prismatic, 2, unsigned);
            printf(", \"gripper\": "); LIST("%u", x.gripper, 2, unsigned);
            printf(", \"latched\": %u}}", x.latched);
        } else if (kind == 3 && n == sizeof(float_ValveCommand)) {
            float_ValveCommand x; memcpy(&x, p, n);
            printf("{\"ValveCommand\": {"); stamp(&x.stamp);
            printf(", \"on_ns\": "); LIST("%u", x.on_ns, FLOAT_NOZZLES, unsigned);
            printf(", \"period_ns\": %u, \"safe\": %u}}", x.period_ns, x.safe);
        } else if (kind == 4 && n == sizeof(float_ServoCommand)) {
            float_ServoCommand x; memcpy(&x, p, n);
            printf("{\"ServoCommand\": {"); stamp(&x.stamp);
            printf(", \"q_set\": "); reals(x.q_set, FLOAT_JOINTS, 1);
            printf(", \"qd_ff\": "); reals(x.qd_ff, FLOAT_JOINTS, 1);
            printf(", \"hold\": %u", x.hold);
            printf(", \"prismatic\": "); LIST("%u", x.prismatic, 2, unsigned);
            printf(", \"gripper\": "); LIST("%u", x.gripper, 2, unsigned);
            printf("}}");
        } else {
            fprintf(stderr, "record at %zu: kind %u, length %u\n", at, kind, n);
            return 1;
        }
        at += 5 + n + 4;
    }
    printf("]\n");
    return 0;
}

static void constants(void) {
    printf("{\"MAX_BULBS\": %d, \"JOINTS\": %d, \"NOZZLES\": %d, ", FLOAT_MAX_BULBS, FLOAT_JOINTS,
           FLOAT_NOZZLES);
    printf("\"HW_PSD\": \"%s\", \"HW_ENCODERS\": \"%s\", \"HW_VALVES\": \"%s\", \"HW_SERVOS\": \"%s\", ",
           FLOAT_SERVICE_HW_PSD, FLOAT_SERVICE_HW_ENCODERS, FLOAT_SERVICE_HW_VALVES,
           FLOAT_SERVICE_HW_SERVOS);
    printf("\"SUBSCRIBER_BUFFER\": %d, \"HISTORY\": %d}\n", FLOAT_SUBSCRIBER_BUFFER, FLOAT_HISTORY);
}

int main(int argc, char **argv) {
    if (argc >= 2 && strcmp(argv[1], "layout") == 0) { layout(); return 0; }
    if (argc >= 2 && strcmp(argv[1], "constants") == 0) { constants(); return 0; }
    if (argc >= 3 && strcmp(argv[1], "decode") == 0) return decode(argv[2]);
    fprintf(stderr, "usage: check_wire layout | decode LOG\n");
    return 2;
}
