"""The lab's code of the external-robot test: runs every episode a campaign offers through
``mulligan_planner.campaign``, answering each with the recording and outcome that the same
campaign run on the native simulator gave the episode at that place in its order.

Usage: python external_client.py URL ANSWERS.json   (ANSWERS: a list of {state, mcap, success,
failed_stage, duration_s}, in the native campaign's episode order). Prints one JSON line.
"""

import json
import sys

from mulligan_planner.campaign import ApiError, Campaign

url, answers_path = sys.argv[1], sys.argv[2]
answers = json.load(open(answers_path))
campaign = Campaign(url)
seen, models, labels, refused = 0, 0, [], []
for i, ep in enumerate(campaign.episodes(give_up_s=600)):
    want = answers[i]
    assert list(ep.initial_state) == want["state"], (i, ep.initial_state, want["state"])
    if ep.models:
        assert ep.actor()[:1] == b"\x08", "an ONNX model (protobuf field 1)"
        models += 1
    if ep.label:
        labels.append(ep.label)
    if i == 0:
        # Out of turn and malformed: refused, nothing changed; then the real answer.
        for call in (
            lambda: campaign._call("POST", f"/v1/episodes/{ep.id + 1}/report", body={"success": True, "duration_s": 1.0}),
            lambda: ep.report(success=False, failed_stage=99, duration_s=1.0),
            lambda: ep.report(success=True, duration_s=-1.0),
            lambda: ep.report(success=True, duration_s=1.0, recording=b"not an mcap"),
        ):
            try:
                call()
                raise SystemExit("a bad report was taken")
            except ApiError as e:
                refused.append(e.field)
        # A recording uploaded with a bad report is kept only with a good one: start clean.
        campaign._call("PUT", f"/v1/episodes/{ep.id}/recording", body=open(want["mcap"], "rb").read())
    ep.report(
        success=want["success"],
        failed_stage=want["failed_stage"],
        duration_s=want["duration_s"],
        recording=want["mcap"],
    )
    seen += 1
print(json.dumps({"episodes": seen, "models": models, "labels": labels, "refused": refused}))
