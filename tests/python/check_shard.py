"""Reads a lodestar shard with the independent Python MCAP client and checks it against the
values lodestar says it wrote. Usage: check_shard.py SHARD.mcap EXPECTED.json"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(shard_path: str, expected_path: str) -> None:
    expected = json.load(open(expected_path))
    with open(shard_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        compressions = {c.compression for c in summary.chunk_indexes}
        assert compressions == {"zstd"}, compressions
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["lodestar.shard"]["sample_count"] == str(len(expected["samples"])), meta
        samples = []
        counts = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/lodestar/sample":
                assert schema.name == "lodestar.Sample"
                assert message.log_time == decoded.ordinal
                samples.append(decoded)
            elif channel.topic == "/lodestar/preview":
                assert schema.name == "foxglove.RawImage" and decoded.encoding == "mono8"
                assert len(decoded.data) == decoded.width * decoded.height == 64 * 64
            elif channel.topic == "/lodestar/annotations":
                assert schema.name == "foxglove.ImageAnnotations" and len(decoded.circles) == 2
    assert len(samples) == len(expected["samples"]), (len(samples), len(expected["samples"]))
    assert counts.get("/lodestar/preview") == len(samples), counts
    banded = 0
    for got, want in zip(samples, expected["samples"]):
        assert got.ordinal == want["ordinal"]
        assert got.map_family == want["map_family"], (got.map_family, want["map_family"])
        assert got.map_width == want["map_width"] and got.map_height == want["map_height"]
        assert abs(got.start.x - want["start"][0]) < 1e-12 and abs(got.start.y - want["start"][1]) < 1e-12
        assert abs(got.goal.x - want["goal"][0]) < 1e-12 and abs(got.goal.y - want["goal"][1]) < 1e-12
        assert got.runs_attempted == want["runs_attempted"] and got.runs_failed == want["runs_failed"]
        assert len(got.paths) == want["paths"], (len(got.paths), want["paths"])
        p = got.paths[0]
        first = (p.x0 / got.path_scale, p.y0 / got.path_scale)
        assert first == tuple(want["first_point"]), (first, want["first_point"])
        bits = sum(bin(b).count("1") for b in got.region)
        assert bits == want["region_cells"], (bits, want["region_cells"])
        obstacles = sum(bin(b).count("1") for b in got.occupancy)
        assert obstacles == want["obstacle_cells"], (obstacles, want["obstacle_cells"])
        band = sum(bin(b).count("1") for b in got.near_optimal_region)
        assert band == want["near_optimal_cells"], (band, want["near_optimal_cells"])
        assert got.near_optimal_delta == want["near_optimal_delta"]
        banded += band > 0
    print(f"python mcap client: {len(samples)} samples decoded and matched, {banded} with the near-optimal band; channels {counts}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
