"""Example: print layoutd's aligned poses and layouts (PyPI ``iceoryx2`` 0.10).

    pip install iceoryx2==0.10.0
    python3 subscribe_poses.py [ROOT]

Opens the existing services (run it after layoutd started, as the same user)
and polls with ``node.wait``; an application that must not poll attaches a
listener of the event service of the same name to a WaitSet.
"""

import sys

import iceoryx2 as iox2

import layoutd_ipc as schema

root = sys.argv[1] if len(sys.argv) > 1 else schema.DEFAULT_ROOT
node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)


def open_service(topic, payload):
    return (
        node.service_builder(iox2.ServiceName.new(schema.service_name(root, topic)))
        .publish_subscribe(payload)
        .open()
    )


poses = open_service("pose", schema.AlignedPose).subscriber_builder().create()
layouts = open_service("layout", schema.Layout).subscriber_builder().create()

try:
    while True:
        node.wait(iox2.Duration.from_millis(20))
        while (sample := poses.receive()) is not None:
            p = sample.payload().contents
            x, y, theta = p.lidar_pose
            state = schema.ALIGNMENT_STATES.get(p.alignment_state, "?")
            print(f"pose kf={p.keyframe_id} x={x:.3f} y={y:.3f} theta={theta:.3f} {state}")
        while (sample := layouts.receive()) is not None:
            lay = sample.payload().contents
            print(f"layout kf={lay.keyframe_id} walls={lay.wall_count} corners={lay.corner_count}")
except iox2.NodeWaitFailure:
    pass
