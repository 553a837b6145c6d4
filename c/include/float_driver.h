/*
 * float_driver.h: the FLOAT rig's hardware boundary for drivers in C, over the rig's own
 * iceoryx2 transport. Link target/<profile>/libfloat_driver.a, built by
 * `cargo build -p float-driver-c`, with what rustc's --print native-static-libs names:
 * -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc. The payloads are those of float_wire.h.
 * A function that fails returns NULL or -1; float_driver_error() says why (per thread).
 * A float_driver is not thread-safe: use each from one thread at a time.
 */
#ifndef FLOAT_DRIVER_H
#define FLOAT_DRIVER_H

#include "float_wire.h"

typedef struct FloatDriver float_driver;

/* Joins the rig the rig file describes (its iceoryx2 config and domain) as node_name. */
float_driver *float_driver_open(const char *rig_file, const char *node_name);

/* Publishes one tick's frames: the encoder frame, then the PSD frame, each with its
 * notify on "<service>.ready" (stamp.sent_ns set here). 0, or -1. */
int float_driver_publish(float_driver *d, const float_EncoderFrame *enc, const float_PsdFrame *psd);

/* Waits at most timeout_s for the commands of `tick`: bit 1 the valve command came (copied
 * into *valves), bit 2 the servo command (into *servos); -1 on failure. */
int float_driver_commands(float_driver *d, uint64_t tick, double timeout_s,
                          float_ValveCommand *valves, float_ServoCommand *servos);

/* Leaves the rig. */
void float_driver_close(float_driver *d);

/* This thread's last failure, "" if none. */
const char *float_driver_error(void);

#endif /* FLOAT_DRIVER_H */
