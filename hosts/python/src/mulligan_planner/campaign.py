"""The lab's side of a campaign with ``robot = "external"``: the campaign plans, blinds, records
the outcomes and trains; the lab's own code (LeRobot, a ROS stack, anything) runs the episodes.

Usage::

    from mulligan_planner.campaign import Campaign

    campaign = Campaign("http://127.0.0.1:7878")        # what `mulligan campaign run` printed
    for ep in campaign.episodes():                       # until the campaign is complete
        actor = ep.actor()                               # the ONNX bytes to deploy, if any
        ...                                              # reset to ep.placement, run the episode
        ep.report(success=True, duration_s=12.5, recording="episode.mcap")

Everything goes through the runner's ``/v1/`` HTTP API (standard library only). A refusal
raises :class:`ApiError` naming the field, and changes nothing on the campaign's side.
"""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Optional, Sequence

__all__ = ["ApiError", "Campaign", "Episode"]


class ApiError(Exception):
    """The campaign refused a call: ``status`` (HTTP), ``field`` and the message."""

    def __init__(self, status: int, field: str, message: str):
        super().__init__(message)
        self.status = status
        self.field = field


@dataclass(frozen=True)
class Episode:
    """One episode the campaign offers: run it, then :meth:`report` (or :meth:`abort`)."""

    campaign: "Campaign"
    id: int
    round: int
    #: What the robot runs it for: demo, counterfactual, collection or evaluation.
    purpose: str
    #: Whether the operator may take over.
    supervised: bool
    #: The blinded label of an evaluation episode (never the arm).
    label: Optional[str]
    initial_state: Sequence[float]
    #: Where every object goes: ``{"objects": [{"name", "kind", "pose": {x, y, z, yaw}, …}]}``.
    placement: dict
    #: The models to deploy (paths on the server), or None for a demonstration.
    models: Optional[dict]
    #: How the runner would deploy them: ``{"seed", "best_of_n", "rerank"}``.
    policy: Optional[dict]
    horizon_steps: int

    def actor(self) -> Optional[bytes]:
        """The actor's ONNX bytes, or None when no policy is deployed."""
        return self._model("actor")

    def critic(self) -> Optional[bytes]:
        """The critic's ONNX bytes, or None."""
        return self._model("critic")

    def _model(self, which: str) -> Optional[bytes]:
        path = (self.models or {}).get(which)
        return self.campaign._call("GET", path, raw=True) if path else None

    def report(
        self,
        success: bool,
        duration_s: float,
        failed_stage: Optional[int] = None,
        recording: "str | Path | bytes | None" = None,
    ) -> None:
        """How the episode ended: ``success``, for a failure the earliest stage not held, its
        length in robot seconds, and optionally its recording (an MCAP file in Mulligan's episode
        format, as a path or bytes), which the campaign records and trains on."""
        if recording is not None:
            data = recording if isinstance(recording, bytes) else Path(recording).read_bytes()
            self.campaign._call("PUT", f"/v1/episodes/{self.id}/recording", body=data)
        body: dict[str, Any] = {"success": bool(success), "duration_s": float(duration_s)}
        if failed_stage is not None:
            body["failed_stage"] = int(failed_stage)
        self.campaign._call("POST", f"/v1/episodes/{self.id}/report", body=body)

    def abort(self, reason: str) -> None:
        """Calls the episode off: nothing is recorded and the campaign offers it again."""
        self.campaign._call("POST", f"/v1/episodes/{self.id}/abort", body={"reason": reason})


class Campaign:
    """A running campaign's episode API at ``url`` (with its ``token`` off loopback)."""

    def __init__(self, url: str, token: Optional[str] = None, timeout: float = 30.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout = timeout

    def _call(self, method: str, path: str, body: Any = None, raw: bool = False) -> Any:
        headers = {}
        data = None
        if isinstance(body, bytes):
            data, headers["Content-Type"] = body, "application/octet-stream"
        elif body is not None:
            data, headers["Content-Type"] = json.dumps(body).encode(), "application/json"
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        request = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                payload = response.read()
        except urllib.error.HTTPError as e:
            text = e.read().decode("utf-8", "replace")
            try:
                err = json.loads(text)
                raise ApiError(e.code, err.get("field", ""), err.get("error", text)) from None
            except ValueError:
                raise ApiError(e.code, "", text) from None
        return payload if raw else json.loads(payload)

    def next(self) -> "Episode | str":
        """The episode the campaign waits for, or ``"waiting"`` (it trains or plans) or
        ``"complete"``."""
        answer = self._call("GET", "/v1/episodes/next")
        if answer["status"] != "ready":
            return answer["status"]
        e = answer["episode"]
        return Episode(
            campaign=self,
            id=e["id"],
            round=e["round"],
            purpose=e["purpose"],
            supervised=e["supervised"],
            label=e.get("label"),
            initial_state=tuple(e["initial_state"]),
            placement=e["placement"],
            models=e.get("models"),
            policy=e.get("policy"),
            horizon_steps=e["horizon_steps"],
        )

    def episodes(self, poll_s: float = 0.05, give_up_s: Optional[float] = None) -> Iterator[Episode]:
        """Every episode the campaign offers, in its order, until it is complete; while it trains
        or plans, asks again every ``poll_s`` (for at most ``give_up_s`` at a time, if given)."""
        waited = 0.0
        last = None
        while True:
            answer = self.next()
            if answer == "complete":
                return
            if isinstance(answer, Episode) and answer.id != last:
                waited, last = 0.0, answer.id
                yield answer
                continue
            if give_up_s is not None and waited > give_up_s:
                raise TimeoutError(f"the campaign offered no episode for {waited:.0f} s")
            time.sleep(poll_s)
            waited += poll_s
