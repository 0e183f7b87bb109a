"""`final_eval`: the eval line a finished run wrote at its last step (`srrl train --resume`)."""

from __future__ import annotations

import json

from shared.train.standalone import final_eval


def test_a_cut_last_line_does_not_hide_the_final_eval(tmp_path):
    """A run stopped while its metrics were written ends in a cut line: it is passed over, as
    `current_step` does, not a JSONDecodeError out of `srrl train --resume`."""
    lines = [
        json.dumps({"kind": "eval", "step": 100, "return_mean": 1.0}),
        json.dumps({"kind": "eval", "step": 120, "return_mean": 2.0}),
        '{"kind": "progress", "st',
    ]
    (tmp_path / "metrics.jsonl").write_text("\n".join(lines))
    assert final_eval(tmp_path, 120) == {"return_mean": 2.0}
    assert final_eval(tmp_path, 130) is None
    assert final_eval(tmp_path / "none", 120) is None
