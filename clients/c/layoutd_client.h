/*
 * layoutd client library (liblayoutd_client): layoutd's topics and control
 * service for C and C++, without iceoryx2's own C binding.
 *
 *   cc app.c $(pkg-config --cflags --libs layoutd-client)
 *
 * layoutd_client_connect() reads the layoutd config (the given path, else
 * $LAYOUTD_CONFIG, else /etc/layoutd/layoutd.toml when it exists, else the
 * defaults) for the service root and the iceoryx2 config, and checks the
 * schema version of the services under the root. Subscribers receive the
 * structs of layoutd_ipc.h, copied into the caller's memory; a receive
 * sleeps (no polling) until a message arrives or the timeout passes.
 *
 * Every function returns a layoutd_result (0 = LAYOUTD_OK) and writes its
 * results through out-pointers; after a failure layoutd_last_error() says
 * why (what was used: config, root, iceoryx2 root path). Timeouts are in
 * milliseconds; negative waits forever, 0 does not wait. A client and its
 * subscribers belong to the thread that made them. Every process sharing
 * the services must run as the same user: iceoryx2 grants access to the
 * owner only (LAYOUTD_ERR_PERMISSION otherwise).
 *
 * Mirrors clients/rust/src/ffi.rs (checked by the layoutd-client crate's
 * c_abi test: every function here is exported and called with these types).
 */
#ifndef LAYOUTD_CLIENT_H
#define LAYOUTD_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "layoutd_ipc.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Result codes. */
typedef int layoutd_result;
#define LAYOUTD_OK 0
/* A null pointer or an argument that is not valid (a path not UTF-8). */
#define LAYOUTD_ERR_INVALID_ARGUMENT 1
/* The layoutd config (or the iceoryx2 config it names) is unreadable or invalid. */
#define LAYOUTD_ERR_CONFIG 2
/* No publisher (no layoutd) under the root at the iceoryx2 root path. */
#define LAYOUTD_ERR_NO_SERVICE 3
/* A publisher is attached but nothing arrived within the timeout. */
#define LAYOUTD_ERR_NO_MESSAGES 4
/* Another user's iceoryx2 files: iceoryx2 grants access to the owner only. */
#define LAYOUTD_ERR_PERMISSION 5
/* The services speak another schema version (LAYOUTD_SCHEMA_VERSION). */
#define LAYOUTD_ERR_SCHEMA_MISMATCH 6
/* The caller's buffer was too small: the message was cut to it. */
#define LAYOUTD_ERR_TRUNCATED 7
/* The daemon answered that the command failed, or did not answer in time. */
#define LAYOUTD_ERR_REFUSED 8
/* A signal interrupted the wait. */
#define LAYOUTD_ERR_INTERRUPTED 9
/* Any other iceoryx2 failure. */
#define LAYOUTD_ERR_IPC 10
/* A bug in the library (a panic caught at the boundary). */
#define LAYOUTD_ERR_PANIC 11

/* Waits forever. */
#define LAYOUTD_WAIT_FOREVER (-1)
/* Most samples a scan can carry (size of a scan buffer that is never cut). */
#define LAYOUTD_SCAN_MAX_SAMPLES 8192

typedef struct layoutd_client layoutd_client;
typedef struct layoutd_pose_subscriber layoutd_pose_subscriber;
typedef struct layoutd_layout_subscriber layoutd_layout_subscriber;
typedef struct layoutd_alignment_subscriber layoutd_alignment_subscriber;
typedef struct layoutd_scan_subscriber layoutd_scan_subscriber;
typedef struct layoutd_labels_subscriber layoutd_labels_subscriber;

/* The calling thread's last failure ("" when none), valid until its next failure. */
const char* layoutd_last_error(void);
/* The schema version the library speaks (must equal LAYOUTD_SCHEMA_VERSION). */
uint32_t layoutd_schema_version(void);

/* Connects (config_path NULL: found as layoutd finds it); *out set on success. */
layoutd_result layoutd_client_connect(const char* config_path, layoutd_client** out);
/* Frees a client (NULL: nothing); its subscribers stay usable. */
void layoutd_client_free(layoutd_client* client);
/* The service root (valid while the client lives). */
const char* layoutd_client_root(const layoutd_client* client);
/* The daemon's alignment status over the control service (out may be NULL). */
layoutd_result layoutd_client_status(layoutd_client* client, int32_t timeout_ms, layoutd_AlignmentStatus* out);
/* Drops the alignment and searches anew; the status after it (out may be NULL). */
layoutd_result layoutd_client_realign(layoutd_client* client, int32_t timeout_ms, layoutd_AlignmentStatus* out);

/* Fixed-size topics: open, wait for a publisher, receive into *out, free. */
layoutd_result layoutd_pose_subscriber_open(layoutd_client* client, layoutd_pose_subscriber** out);
layoutd_result layoutd_pose_wait_for_publisher(layoutd_pose_subscriber* sub, int32_t timeout_ms);
layoutd_result layoutd_pose_receive(layoutd_pose_subscriber* sub, int32_t timeout_ms, layoutd_AlignedPose* out);
void layoutd_pose_subscriber_free(layoutd_pose_subscriber* sub);

layoutd_result layoutd_layout_subscriber_open(layoutd_client* client, layoutd_layout_subscriber** out);
layoutd_result layoutd_layout_wait_for_publisher(layoutd_layout_subscriber* sub, int32_t timeout_ms);
layoutd_result layoutd_layout_receive(layoutd_layout_subscriber* sub, int32_t timeout_ms, layoutd_Layout* out);
void layoutd_layout_subscriber_free(layoutd_layout_subscriber* sub);

layoutd_result layoutd_alignment_subscriber_open(layoutd_client* client, layoutd_alignment_subscriber** out);
layoutd_result layoutd_alignment_wait_for_publisher(layoutd_alignment_subscriber* sub, int32_t timeout_ms);
layoutd_result layoutd_alignment_receive(layoutd_alignment_subscriber* sub, int32_t timeout_ms,
                                         layoutd_AlignmentStatus* out);
void layoutd_alignment_subscriber_free(layoutd_alignment_subscriber* sub);

/* Header + slice topics: the header into *header, up to capacity elements
 * into items (NULL when capacity is 0), the number published into *count;
 * more than capacity: LAYOUTD_ERR_TRUNCATED (the message is consumed). */
layoutd_result layoutd_scan_subscriber_open(layoutd_client* client, layoutd_scan_subscriber** out);
layoutd_result layoutd_scan_wait_for_publisher(layoutd_scan_subscriber* sub, int32_t timeout_ms);
layoutd_result layoutd_scan_receive(layoutd_scan_subscriber* sub, int32_t timeout_ms, layoutd_ScanHeader* header,
                                    layoutd_LidarSample* items, size_t capacity, size_t* count);
void layoutd_scan_subscriber_free(layoutd_scan_subscriber* sub);

/* Labels: one byte per pixel, row-major, header->width * header->height. */
layoutd_result layoutd_labels_subscriber_open(layoutd_client* client, layoutd_labels_subscriber** out);
layoutd_result layoutd_labels_wait_for_publisher(layoutd_labels_subscriber* sub, int32_t timeout_ms);
layoutd_result layoutd_labels_receive(layoutd_labels_subscriber* sub, int32_t timeout_ms, layoutd_LabelsHeader* header,
                                      uint8_t* items, size_t capacity, size_t* count);
void layoutd_labels_subscriber_free(layoutd_labels_subscriber* sub);

#ifdef __cplusplus
}
#endif

#endif /* LAYOUTD_CLIENT_H */
