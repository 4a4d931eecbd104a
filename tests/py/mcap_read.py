"""Reads a record.mcap with the `mcap` Python package and prints a JSON summary for
tests/mcap.rs: per topic the schema, the message count, whether the log times never
decrease, and the last message decoded; the metadata records' names and keys; the
attachments' names. Every message of every channel is decoded with its schema (protobuf
through mcap-protobuf-support): one that does not decode fails the script."""
import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from google.protobuf.json_format import MessageToDict


def main(path):
    topics = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            t = topics.setdefault(channel.topic, {
                "schema": schema.name if schema else None,
                "encoding": channel.message_encoding,
                "count": 0,
                "log_time_monotonic": True,
                "last_log_time": 0,
                "first_publish_time": message.publish_time,
            })
            t["count"] += 1
            if message.log_time < t["last_log_time"]:
                t["log_time_monotonic"] = False
            t["last_log_time"] = message.log_time
            t["last_publish_time"] = message.publish_time
            t["last"] = MessageToDict(decoded, preserving_proto_field_name=True,
                                      always_print_fields_with_no_presence=True)
            if schema and schema.name == "foxglove.PosesInFrame":
                # The doubles themselves (json.dumps writes the shortest round trip);
                # MessageToDict may round them.
                t["last_poses"] = [[repr(v) for v in (p.position.x, p.position.y, p.orientation.z, p.orientation.w)]
                                   for p in decoded.poses]
        f.seek(0)
        reader = make_reader(f)
        meta = {m.name: sorted(m.metadata.keys()) for m in reader.iter_metadata()}
        f.seek(0)
        reader = make_reader(f)
        atts = [a.name for a in reader.iter_attachments()]
        summary = reader.get_summary()
        chunks = [c.compression for c in summary.chunk_indexes] if summary else []
    print(json.dumps({"topics": topics, "metadata": meta, "attachments": atts,
                      "chunk_compression": sorted(set(chunks))}))


if __name__ == "__main__":
    main(sys.argv[1])
