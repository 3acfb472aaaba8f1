"""Decodes std_srvs/srv/Trigger responses with a CDR reader the project did
not write (rosbags' deserialize_cdr; the type registered from its ROS 2
definition, as rosbags' Jazzy store has no std_srvs) and prints each as one
JSON line {"success": ..., "message": ...}.

Usage: decode_trigger.py HEX... (the serialized responses, as hex).
"""

import json
import sys

from rosbags.typesys import Stores, get_typestore, get_types_from_msg


def main() -> int:
    store = get_typestore(Stores.ROS2_JAZZY)
    # rosbags reads a .msg name as package/msg/Type: the layout is what counts.
    name = "std_srvs/msg/Trigger_Response"
    store.register(get_types_from_msg("bool success\nstring message\n", name))
    for h in sys.argv[1:]:
        msg = store.deserialize_cdr(bytes.fromhex(h), name)
        print(json.dumps({"success": bool(msg.success), "message": msg.message}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
