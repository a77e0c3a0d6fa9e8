"""Optional check (not run in CI): Python's `mcap` and `mcap-ros2-support` readers open lfd's MCAP logs and decode
every message with the schema embedded in the file. Usage: python check_mcap.py FILE.mcap ..."""
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

for path in sys.argv[1:]:
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        counts = Counter()
        for schema, channel, message, msg in reader.iter_decoded_messages():
            counts[(channel.topic, schema.name)] += 1
            if counts[(channel.topic, schema.name)] == 1:
                stamp = getattr(msg, "header", None)
                print(f"  {channel.topic} ({schema.name}): first message {type(msg).__name__}"
                      + (f", stamp {stamp.stamp.sec}.{stamp.stamp.nanosec:09d}" if stamp else ""))
        print(f"{path}: " + ", ".join(f"{t} {n}" for (t, _), n in sorted(counts.items())))
