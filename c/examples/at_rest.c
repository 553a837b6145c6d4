/*
 * A driver in C: the robot at rest, no bulb seen. It publishes the encoder and PSD frames
 * of each tick (joints at zero counts, every spot lost) and checks that the rig holds
 * safe: every valve command closed, every servo command holding. Exit 0 after `ticks`
 * ticks held safe (the rig's run then ends as done), 1 on an unsafe command or a
 * missing one, 2 on bad usage.
 *
 *     at_rest RIG.toml [TICKS]
 */
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>

#include "float_driver.h"

static volatile sig_atomic_t stop = 0;
static void on_term(int s) { (void)s; stop = 1; }

int main(int argc, char **argv) {
    if (argc < 2) { fprintf(stderr, "usage: at_rest RIG.toml [TICKS]\n"); return 2; }
    long ticks = argc > 2 ? atol(argv[2]) : 300;
    signal(SIGTERM, on_term);
    float_driver *d = float_driver_open(argv[1], "c-driver");
    if (!d) { fprintf(stderr, "at_rest: %s\n", float_driver_error()); return 1; }
    const uint64_t period_ns = 10000000; /* 100 Hz */
    if (ticks <= 0) { fprintf(stderr, "at_rest: TICKS must be > 0\n"); return 2; }
    uint64_t k = 0;
    for (; k < (uint64_t)ticks && !stop; k++) {
        float_EncoderFrame enc = {0};
        float_PsdFrame psd = {0};
        enc.stamp.tick = psd.stamp.tick = k;
        enc.stamp.tick_ns = psd.stamp.tick_ns = k * period_ns;
        if (float_driver_publish(d, &enc, &psd) != 0) {
            fprintf(stderr, "at_rest: %s\n", float_driver_error());
            return 1;
        }
        float_ValveCommand v;
        float_ServoCommand s;
        int got = float_driver_commands(d, k, 5.0, &v, &s);
        if (got != 3) {
            fprintf(stderr, "at_rest: tick %llu: commands %d (%s)\n", (unsigned long long)k, got,
                    float_driver_error());
            return 1;
        }
        for (int n = 0; n < FLOAT_NOZZLES; n++) {
            if (v.on_ns[n] != 0) {
                fprintf(stderr, "at_rest: tick %llu: valve %d open %u ns\n", (unsigned long long)k,
                        n, v.on_ns[n]);
                return 1;
            }
        }
        if (!s.hold) {
            fprintf(stderr, "at_rest: tick %llu: joints not held\n", (unsigned long long)k);
            return 1;
        }
    }
    float_driver_close(d);
    if (k < (uint64_t)ticks) {
        fprintf(stderr, "at_rest: stopped after %llu of %ld ticks\n", (unsigned long long)k, ticks);
        return 1;
    }
    printf("at_rest: held safe for %llu ticks\n", (unsigned long long)k);
    return 0;
}
