/*
 * Calls every function of layoutd_client.h with the header's types (built
 * with -Werror, so a declaration that does not fit its use fails to
 * compile), linked against liblayoutd_client, under a root where nothing
 * publishes: checks the result codes and error messages of the paths that
 * need no daemon. Prints "ok N" with the number of checks.
 *
 *   abi_check CONFIG ROOT
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "layoutd_client.h"

static int checks = 0;
static int failed = 0;

static void check(int cond, const char* what) {
    ++checks;
    if (!cond) {
        ++failed;
        fprintf(stderr, "FAILED: %s (last error: %s)\n", what, layoutd_last_error());
    }
}

static void check_code(layoutd_result got, layoutd_result want, const char* what) {
    ++checks;
    if (got != want) {
        ++failed;
        fprintf(stderr, "FAILED: %s: got %d, want %d (last error: %s)\n", what, got, want, layoutd_last_error());
    }
}

int main(int argc, char** argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: abi_check CONFIG ROOT\n");
        return 2;
    }
    check(layoutd_schema_version() == LAYOUTD_SCHEMA_VERSION, "schema version");

    layoutd_client* client = NULL;
    check_code(layoutd_client_connect(argv[1], NULL), LAYOUTD_ERR_INVALID_ARGUMENT, "connect(out NULL)");
    check(strstr(layoutd_last_error(), "null pointer") != NULL, "null pointer named");
    check_code(layoutd_client_connect("/nonexistent/layoutd.toml", &client), LAYOUTD_ERR_CONFIG, "connect(missing)");
    check(strstr(layoutd_last_error(), "/nonexistent/layoutd.toml") != NULL, "missing config named");
    check(client == NULL, "no client on failure");
    check_code(layoutd_client_connect(argv[1], &client), LAYOUTD_OK, "connect");
    if (client == NULL) {
        return 1;
    }
    check(strcmp(layoutd_client_root(client), argv[2]) == 0, "root from the config");
    check(strcmp(layoutd_client_root(NULL), "") == 0, "root(NULL)");

    layoutd_AlignmentStatus status;
    check_code(layoutd_client_status(client, 50, &status), LAYOUTD_ERR_NO_SERVICE, "status without layoutd");
    check(strstr(layoutd_last_error(), "no layoutd under root") != NULL, "status says no layoutd");
    check_code(layoutd_client_realign(client, 50, NULL), LAYOUTD_ERR_NO_SERVICE, "realign without layoutd");
    check_code(layoutd_client_status(NULL, 50, &status), LAYOUTD_ERR_INVALID_ARGUMENT, "status(NULL)");

    layoutd_pose_subscriber* poses = NULL;
    layoutd_AlignedPose pose;
    check_code(layoutd_pose_subscriber_open(client, &poses), LAYOUTD_OK, "pose open");
    check_code(layoutd_pose_wait_for_publisher(poses, 0), LAYOUTD_ERR_NO_SERVICE, "pose wait");
    check(strstr(layoutd_last_error(), argv[2]) != NULL, "the root named");
    check_code(layoutd_pose_receive(poses, 10, &pose), LAYOUTD_ERR_NO_SERVICE, "pose receive");
    check_code(layoutd_pose_receive(poses, 0, NULL), LAYOUTD_ERR_INVALID_ARGUMENT, "pose receive(NULL)");
    check_code(layoutd_pose_receive(NULL, 0, &pose), LAYOUTD_ERR_INVALID_ARGUMENT, "pose receive(sub NULL)");
    check_code(layoutd_pose_subscriber_open(NULL, &poses), LAYOUTD_ERR_INVALID_ARGUMENT, "pose open(NULL)");

    layoutd_layout_subscriber* layouts = NULL;
    layoutd_Layout* layout = malloc(sizeof *layout);
    check_code(layoutd_layout_subscriber_open(client, &layouts), LAYOUTD_OK, "layout open");
    check_code(layoutd_layout_wait_for_publisher(layouts, 0), LAYOUTD_ERR_NO_SERVICE, "layout wait");
    check_code(layoutd_layout_receive(layouts, 0, layout), LAYOUTD_ERR_NO_SERVICE, "layout receive");

    layoutd_alignment_subscriber* alignment = NULL;
    check_code(layoutd_alignment_subscriber_open(client, &alignment), LAYOUTD_OK, "alignment open");
    check_code(layoutd_alignment_wait_for_publisher(alignment, 0), LAYOUTD_ERR_NO_SERVICE, "alignment wait");
    check_code(layoutd_alignment_receive(alignment, 0, &status), LAYOUTD_ERR_NO_SERVICE, "alignment receive");

    layoutd_scan_subscriber* scans = NULL;
    layoutd_ScanHeader scan_header;
    static layoutd_LidarSample samples[LAYOUTD_SCAN_MAX_SAMPLES];
    size_t count = 0;
    check_code(layoutd_scan_subscriber_open(client, &scans), LAYOUTD_OK, "scan open");
    check_code(layoutd_scan_wait_for_publisher(scans, 0), LAYOUTD_ERR_NO_SERVICE, "scan wait");
    check_code(layoutd_scan_receive(scans, 0, &scan_header, samples, LAYOUTD_SCAN_MAX_SAMPLES, &count),
               LAYOUTD_ERR_NO_SERVICE, "scan receive");
    check_code(layoutd_scan_receive(scans, 0, &scan_header, NULL, 5, &count), LAYOUTD_ERR_INVALID_ARGUMENT,
               "scan receive(items NULL, capacity 5)");

    layoutd_labels_subscriber* labels = NULL;
    layoutd_LabelsHeader labels_header;
    uint8_t pixels[16];
    check_code(layoutd_labels_subscriber_open(client, &labels), LAYOUTD_OK, "labels open");
    check_code(layoutd_labels_wait_for_publisher(labels, 0), LAYOUTD_ERR_NO_SERVICE, "labels wait");
    check_code(layoutd_labels_receive(labels, 0, &labels_header, pixels, sizeof pixels, &count),
               LAYOUTD_ERR_NO_SERVICE, "labels receive");
    check_code(layoutd_labels_receive(labels, 0, NULL, pixels, sizeof pixels, &count), LAYOUTD_ERR_INVALID_ARGUMENT,
               "labels receive(header NULL)");

    /* Subscribers outlive the client. */
    layoutd_client_free(client);
    check_code(layoutd_pose_receive(poses, 0, &pose), LAYOUTD_ERR_NO_SERVICE, "pose receive after client free");
    layoutd_pose_subscriber_free(poses);
    layoutd_layout_subscriber_free(layouts);
    layoutd_alignment_subscriber_free(alignment);
    layoutd_scan_subscriber_free(scans);
    layoutd_labels_subscriber_free(labels);
    layoutd_client_free(NULL);
    layoutd_pose_subscriber_free(NULL);
    layoutd_layout_subscriber_free(NULL);
    layoutd_alignment_subscriber_free(NULL);
    layoutd_scan_subscriber_free(NULL);
    layoutd_labels_subscriber_free(NULL);
    free(layout);

    if (failed) {
        fprintf(stderr, "%d of %d checks failed\n", failed, checks);
        return 1;
    }
    printf("ok %d\n", checks);
    return 0;
}
