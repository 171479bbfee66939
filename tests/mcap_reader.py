"""The reference MCAP reader opens a caging recording: every channel has a schema, and every
message on every channel decodes with it (protobuf through `mcap-protobuf-support`, JSON
validated against its JSON Schema with `jsonschema`). The scene holds the object and every
robot; the world states, estimates, controls and statuses hold what their channels say.
Prints a JSON summary; exits non-zero on the first failure.

Usage: python3 tests/mcap_reader.py run.mcap
"""

import json
import sys

import jsonschema
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def robot_of(topic):
    """`/status/robot-3` -> 3."""
    return int(topic.rsplit("robot-", 1)[1])


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        decoders = {}
        factory = DecoderFactory()
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            assert schema is not None, f"{channel.topic}: no schema"
            assert schema.data, f"{channel.topic}: an empty schema"
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf", f"{channel.topic}: {schema.encoding}"
                decoder = factory.decoder_for(channel.message_encoding, schema)
                assert decoder is not None, f"{channel.topic}: no protobuf decoder"
            elif channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", f"{channel.topic}: {schema.encoding}"
                validator = jsonschema.Draft202012Validator(json.loads(schema.data))

                def decoder(data, validator=validator):
                    value = json.loads(data)
                    validator.validate(value)
                    return value

            else:
                raise AssertionError(f"{channel.topic}: encoding {channel.message_encoding}")
            decoders[channel.id] = decoder

        robots = sum(1 for c in summary.channels.values() if c.topic.startswith("/status/"))
        assert robots > 0, "no agent's status channel"
        expected = {"object"} | {f"robot-{i}" for i in range(robots)}
        decoded = {}
        for _, channel, message in reader.iter_messages():
            value = decoders[channel.id](message.data)
            topic = channel.topic
            decoded[topic] = decoded.get(topic, 0) + 1
            if topic == "/scene":
                ids = {entity.id for entity in value.entities}
                assert expected <= ids, f"{sorted(expected - ids)} missing from {sorted(ids)}"
            elif topic == "/world_state":
                assert value.robot_count == robots, f"{topic}: {value.robot_count} robots"
                assert len(value.robots) <= robots, f"{topic}: {len(value.robots)} robots"
            elif topic.startswith(("/estimate/", "/control/", "/status/")):
                assert value.robot_id == robot_of(topic), f"{topic}: robot_id {value.robot_id}"
            elif topic == "/launcher/end":
                assert value["end"]["outcome"], topic
        # Every message of every channel was decoded.
        for channel in summary.channels.values():
            count = summary.statistics.channel_message_counts.get(channel.id, 0)
            done = decoded.get(channel.topic, 0)
            assert done == count, f"{channel.topic}: decoded {done} of {count}"
    print(
        json.dumps(
            {
                "channels": len(summary.channels),
                "scene_updates": decoded.get("/scene", 0),
                "world_states": decoded.get("/world_state", 0),
                "messages": sum(decoded.values()),
                "robots": robots,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
