import dataclasses
import json

import pytest

from tcirl_drake.learning.demo_log import (DemoLogError, read_demonstration_log,
                                           write_demonstration_log)


def test_round_trip_keeps_every_sample_and_placement(paper_logs, tmp_path):
    log = paper_logs[0]
    log = dataclasses.replace(log, samples=[      # with hand positions on every other sample
        dataclasses.replace(s, left_pos=(0.4, -0.1, round(0.001 * k, 4)), right_pos=(0.4, 0.1, 0.2))
        if k % 2 else s for k, s in enumerate(log.samples)])
    path = write_demonstration_log(log, tmp_path / "d.jsonl")
    back = read_demonstration_log(path)
    assert back.grid == log.grid and back.rate_hz == log.rate_hz
    assert back.samples == log.samples            # times, objects and hand positions
    assert len(back.samples) > 100 and any(s.left_pos for s in log.samples)
    assert back.placements == log.placements
    assert {o.id: o.kind for o in back.objects} == {o.id: o.kind for o in log.objects}
    assert len(log.objects) == 33                  # every object of the stock, not only the used


def _write(tmp_path, lines, name="bad.jsonl"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


HEADER = json.dumps({"format": "tcirl-demonstration", "version": 1,
                     "grid": {"rows": 2, "cols": 2}, "rate_hz": 100.0,
                     "objects": {"p1": {"type": "part", "shape": "hex", "colour": "red"},
                                 "t1": {"type": "tool", "tool_type": "hex"}}})
SAMPLE = '{"t": 0.0, "left": "t1", "right": "p1"}'
PLACE = '{"t": 0.1, "place": 0, "part": "p1", "tool": "t1"}'


@pytest.mark.parametrize("lines, message", [
    ([HEADER, '{"t": 0.0, "left": "t9", "right": null}', PLACE],
     r"bad.jsonl:2: field 'left': names object 't9', which the header does not declare"),
    ([HEADER, SAMPLE, '{"t": 0.1, "place": 7, "part": "p1"}'],
     r"bad.jsonl:3: field 'place': location 7 is outside the 2x2 grid"),
    ([HEADER, SAMPLE, '{"t": 0.1, "place": 0, "part": "t1"}'],
     r"bad.jsonl:3: field 'part': must name a part, but 't1' is a tool"),
    ([HEADER, '{"t": "soon", "left": null, "right": null}'],
     r"bad.jsonl:2: field 't': must be a finite number"),
    ([HEADER, '{"t": 0.0, "left": null}'], r"bad.jsonl:2: field 'right': is missing"),
    ([HEADER, SAMPLE, '{"t": 0.0, "left": null, "right": null, "speed": 3}'],
     r"bad.jsonl:3: unknown sample fields \['speed'\]"),
    ([HEADER, '{"t": 1.0, "left": null, "right": null}', '{"t": 0.5, "left": null, "right": null}'],
     r"bad.jsonl:3: field 't': time 0.5 is earlier"),
    ([HEADER, SAMPLE, PLACE, '{"t": 0.2, "place": 0, "part": "p1"}'],
     r"bad.jsonl:4: field 'place': location 0 is placed a second time"),
    ([HEADER, "{not json"], r"bad.jsonl:2: is not valid JSON"),
    (['{"format": "something-else"}'], r"bad.jsonl:1: field 'format'"),
    ([HEADER.replace('"rows": 2', '"rows": 0')], r"bad.jsonl:1: field 'grid': grid rows must be"),
    ([HEADER, SAMPLE], r"no placement events"),
    ([HEADER, PLACE], r"no hand-state samples"),
])
def test_malformed_logs_name_file_line_and_field(tmp_path, lines, message):
    with pytest.raises(DemoLogError, match=message):
        read_demonstration_log(_write(tmp_path, lines))


def test_empty_missing_and_binary_files(tmp_path):
    with pytest.raises(DemoLogError, match="the file is empty"):
        read_demonstration_log(_write(tmp_path, [""]))
    with pytest.raises(DemoLogError, match="no such file"):
        read_demonstration_log(tmp_path / "absent.jsonl")
    binary = tmp_path / "bin.jsonl"
    binary.write_bytes(HEADER.encode() + b"\n\xff\xfe\n")
    with pytest.raises(DemoLogError, match=r"bin.jsonl:2: is not UTF-8"):
        read_demonstration_log(binary)
