/*
 * Example: print layoutd's aligned poses with the layoutd client library.
 *
 *   cc subscribe_poses.c $(pkg-config --cflags --libs layoutd-client) -o subscribe_poses
 *   ./subscribe_poses [CONFIG [COUNT]]
 *
 * Connects with the layoutd config CONFIG (default: $LAYOUTD_CONFIG, else
 * /etc/layoutd/layoutd.toml; "-" for that default), waits for layoutd, and
 * prints one JSON line per pose (the fields and names of
 * `layoutctl echo pose --json`) and, once, the first layout (its keyframe,
 * wall count and walls). With COUNT it stops after COUNT poses and the first
 * layout. Run it as the user that runs layoutd (iceoryx2 grants access to
 * the owner only).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "layoutd_client.h"

static void print_double(double x) {
    /* JSON has no NaN nor infinity: null, as serde_json writes them. */
    if (isfinite(x)) {
        printf("%.17g", x);
    } else {
        printf("null");
    }
}

static void print_array(const double* v, size_t n) {
    putchar('[');
    for (size_t i = 0; i < n; ++i) {
        if (i) {
            putchar(',');
        }
        print_double(v[i]);
    }
    putchar(']');
}

static const char* state_name(uint32_t s) {
    switch (s) {
    case LAYOUTD_ALIGNMENT_SEARCHING: return "searching";
    case LAYOUTD_ALIGNMENT_TRACKING: return "tracking";
    case LAYOUTD_ALIGNMENT_REALIGNING: return "realigning";
    case LAYOUTD_ALIGNMENT_LOST: return "lost";
    case LAYOUTD_ALIGNMENT_CONFIRMING: return "confirming";
    default: return "invalid";
    }
}

static const char* localization_name(uint32_t l) {
    switch (l) {
    case LAYOUTD_LOCALIZATION_SESSION: return "session";
    case LAYOUTD_LOCALIZATION_LOCALIZING: return "localizing";
    case LAYOUTD_LOCALIZATION_LOCALIZED: return "localized";
    case LAYOUTD_LOCALIZATION_AMBIGUOUS: return "ambiguous";
    default: return "invalid";
    }
}

static void print_pose(const layoutd_AlignedPose* p) {
    printf("{\"topic\":\"pose\",\"schema_version\":%u,\"alignment_state\":\"%s\",\"keyframe_id\":%llu,"
           "\"stamp_ns\":%llu,\"epoch\":%llu,\"lidar_pose\":",
           p->schema_version, state_name(p->alignment_state), (unsigned long long) p->keyframe_id,
           (unsigned long long) p->stamp_ns, (unsigned long long) p->epoch);
    print_array(p->lidar_pose, 3);
    printf(",\"lidar_covariance\":");
    print_array(p->lidar_covariance, 9);
    printf(",\"camera_valid\":%s,\"camera_position\":", p->camera_valid ? "true" : "false");
    print_array(p->camera_position, 3);
    printf(",\"camera_orientation\":");
    print_array(p->camera_orientation, 4);
    printf(",\"mono_to_unix_ns\":%lld,\"map_id\":\"%016llx\",\"localization\":\"%s\"}\n",
           (long long) p->mono_to_unix_ns, (unsigned long long) p->map_id, localization_name(p->localization));
}

static void print_layout(const layoutd_Layout* l) {
    uint32_t n = l->wall_count < LAYOUTD_MAX_WALLS ? l->wall_count : LAYOUTD_MAX_WALLS;
    printf("{\"topic\":\"layout\",\"keyframe_id\":%llu,\"epoch\":%llu,\"wall_count\":%u,\"walls\":[",
           (unsigned long long) l->keyframe_id, (unsigned long long) l->epoch, n);
    for (uint32_t i = 0; i < n; ++i) {
        const layoutd_Wall* w = &l->walls[i];
        printf("%s{\"id\":%u,\"support\":%u,\"a\":", i ? "," : "", w->id, w->support);
        print_array(w->a, 2);
        printf(",\"b\":");
        print_array(w->b, 2);
        putchar('}');
    }
    printf("]}\n");
}

/* Waits are retried while layoutd is not there yet or silent; any other
 * failure ends the program. */
static int transient(layoutd_result rc) {
    return rc == LAYOUTD_ERR_NO_SERVICE || rc == LAYOUTD_ERR_NO_MESSAGES;
}

int main(int argc, char** argv) {
    const char* config = argc > 1 && strcmp(argv[1], "-") != 0 ? argv[1] : NULL;
    long count = argc > 2 ? strtol(argv[2], NULL, 10) : -1;
    if (layoutd_schema_version() != LAYOUTD_SCHEMA_VERSION) {
        fprintf(stderr, "subscribe_poses: liblayoutd_client speaks schema %u, this program %u\n",
                layoutd_schema_version(), LAYOUTD_SCHEMA_VERSION);
        return 1;
    }
    layoutd_client* client = NULL;
    if (layoutd_client_connect(config, &client) != LAYOUTD_OK) {
        fprintf(stderr, "subscribe_poses: %s\n", layoutd_last_error());
        return 1;
    }
    layoutd_pose_subscriber* poses = NULL;
    layoutd_layout_subscriber* layouts = NULL;
    layoutd_Layout* layout = malloc(sizeof *layout); /* 31 KiB: not on the stack */
    int rc = 1;
    if (layout == NULL || layoutd_pose_subscriber_open(client, &poses) != LAYOUTD_OK
        || layoutd_layout_subscriber_open(client, &layouts) != LAYOUTD_OK) {
        fprintf(stderr, "subscribe_poses: %s\n", layout ? layoutd_last_error() : "out of memory");
        goto out;
    }
    fprintf(stderr, "subscribe_poses: listening on %s/pose and %s/layout\n", layoutd_client_root(client),
            layoutd_client_root(client));
    fflush(stderr);

    long printed = 0;
    int have_layout = 0;
    while (count < 0 || printed < count || !have_layout) {
        layoutd_AlignedPose pose;
        layoutd_result r = LAYOUTD_OK;
        if (count < 0 || printed < count) {
            r = layoutd_pose_receive(poses, 2000, &pose);
            if (r == LAYOUTD_OK) {
                print_pose(&pose);
                ++printed;
            }
        }
        if (!have_layout) {
            /* The layout of a keyframe follows its pose: wait for it only
             * once every pose wanted is printed. */
            int32_t wait = count >= 0 && printed >= count ? 2000 : 0;
            layoutd_result lr = layoutd_layout_receive(layouts, wait, layout);
            if (lr == LAYOUTD_OK) {
                print_layout(layout);
                have_layout = 1;
            } else if (!transient(lr)) {
                r = lr;
            } else if (wait > 0) {
                r = lr;
            }
        }
        fflush(stdout);
        if (r != LAYOUTD_OK) {
            fprintf(stderr, "subscribe_poses: %s\n", layoutd_last_error());
            if (!transient(r)) {
                goto out;
            }
        }
    }
    rc = 0;
out:
    layoutd_layout_subscriber_free(layouts);
    layoutd_pose_subscriber_free(poses);
    layoutd_client_free(client);
    free(layout);
    return rc;
}
