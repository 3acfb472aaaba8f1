/*
 * Example: print layoutd's aligned poses with the iceoryx2 C binding.
 *
 *   cc -I. -I<iceoryx2>/include subscribe_poses.c -liceoryx2_ffi -o subscribe_poses
 *   ./subscribe_poses [ROOT]
 *
 * Opens the existing "<root>/pose" service (start it after layoutd, as the
 * same user) with the type details from layoutd_ipc.h, and polls with
 * iox2_node_wait; an application that must not poll attaches a listener of
 * the event service of the same name to a WaitSet.
 */
#include <stdalign.h>
#include <stdio.h>
#include <string.h>

#include "iox2/iceoryx2.h"
#include "layoutd_ipc.h"

int main(int argc, char** argv) {
    const char* root = argc > 1 ? argv[1] : LAYOUTD_DEFAULT_ROOT;
    char name[256];
    snprintf(name, sizeof name, "%s/pose", root);
    int rc = 1;

    iox2_node_builder_h builder = iox2_node_builder_new(NULL);
    iox2_node_h node = NULL;
    if (iox2_node_builder_create(builder, NULL, iox2_service_type_e_IPC, &node) != IOX2_OK) {
        fprintf(stderr, "cannot create node\n");
        return 1;
    }
    iox2_service_name_h service_name = NULL;
    if (iox2_service_name_new(NULL, name, strlen(name), &service_name) != IOX2_OK) {
        fprintf(stderr, "bad service name %s\n", name);
        goto drop_node;
    }
    iox2_service_builder_h sb = iox2_node_service_builder(&node, NULL, iox2_cast_service_name_ptr(service_name));
    iox2_service_builder_pub_sub_h ps = iox2_service_builder_pub_sub(sb);
    if (iox2_service_builder_pub_sub_set_payload_type_details(
            &ps, iox2_type_variant_e_FIXED_SIZE, LAYOUTD_ALIGNED_POSE_TYPE_NAME,
            strlen(LAYOUTD_ALIGNED_POSE_TYPE_NAME), sizeof(layoutd_AlignedPose), alignof(layoutd_AlignedPose))
        != IOX2_OK) {
        fprintf(stderr, "cannot set the payload type\n");
        goto drop_name;
    }
    iox2_port_factory_pub_sub_h service = NULL;
    if (iox2_service_builder_pub_sub_open(ps, NULL, &service) != IOX2_OK) {
        fprintf(stderr, "cannot open %s (is layoutd running under this root? same schema?)\n", name);
        goto drop_name;
    }
    iox2_port_factory_subscriber_builder_h subb = iox2_port_factory_pub_sub_subscriber_builder(&service, NULL);
    iox2_subscriber_h sub = NULL;
    if (iox2_port_factory_subscriber_builder_create(subb, NULL, &sub) != IOX2_OK) {
        fprintf(stderr, "cannot create the subscriber\n");
        goto drop_service;
    }
    rc = 0;
    while (iox2_node_wait(&node, 0, 20 * 1000 * 1000) == IOX2_OK) {
        for (;;) {
            iox2_sample_h sample = NULL;
            if (iox2_subscriber_receive(&sub, NULL, &sample) != IOX2_OK || sample == NULL) {
                break;
            }
            const layoutd_AlignedPose* p = NULL;
            iox2_sample_payload(&sample, (const void**) &p, NULL);
            printf("pose kf=%llu x=%.3f y=%.3f theta=%.3f state=%u\n", (unsigned long long) p->keyframe_id,
                   p->lidar_pose[0], p->lidar_pose[1], p->lidar_pose[2], p->alignment_state);
            iox2_sample_drop(sample);
        }
    }
    iox2_subscriber_drop(sub);
drop_service:
    iox2_port_factory_pub_sub_drop(service);
drop_name:
    iox2_service_name_drop(service_name);
drop_node:
    iox2_node_drop(node);
    return rc;
}
