"""The reference MCAP reader opens a caging recording: every channel has a schema, the scene
messages decode with their (protobuf) schema and hold the object and every robot, and the JSON
messages parse. Prints a JSON summary; exits non-zero on the first failure.

Usage: python3 tests/mcap_reader.py run.mcap
"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            assert schema is not None, f"{channel.topic}: no schema"
            assert schema.data, f"{channel.topic}: an empty schema"
        robots = sum(1 for c in summary.channels.values() if c.topic.startswith("/status/"))
        assert robots > 0, "no agent's status channel"
        expected = {"object"} | {f"robot-{i}" for i in range(robots)}
        scene_updates = 0
        for _, channel, _, update in reader.iter_decoded_messages(topics=["/scene"]):
            ids = {entity.id for entity in update.entities}
            assert expected <= ids, f"{sorted(expected - ids)} missing from {sorted(ids)}"
            scene_updates += 1
        json_messages = 0
        for _, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                json.loads(message.data)
                json_messages += 1
    print(
        json.dumps(
            {
                "channels": len(summary.channels),
                "scene_updates": scene_updates,
                "json_messages": json_messages,
                "robots": robots,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
