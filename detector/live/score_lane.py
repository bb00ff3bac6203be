"""The full lane as a process of its own: a detector that publishes scores records and no verdicts.

``marlguard detect`` (with lanes "full") starts ``marlguard score-lane`` beside it, with the same connection,
env, shards and model set. The score lane subscribes to the same steps itself, keeps the same windows (the
same episode rules: begins read for their execution mode, spoofed, late or repeated steps rejected, gaps
masked), and scores every full-lane model on them, publishing the scores records exactly as the detector's
full-lane thread does (full_lane.py: same keys, same records, lagging rather than dropping). The verdicts'
process then decodes and scores only its fast lane, and the full lane's decoding and scoring run on the
other core. Its own status line (lag, peak, latency, a failure) goes to the same terminal; a failed lane
exits non-zero, which the detector reports (verdicts go on).
"""

from __future__ import annotations

import dataclasses
import logging
import time

from marlguard.detector.live.full_lane import block_of
from marlguard.detector.live.service import DetectorService, ServiceConfig
from marlguard.detector.modelsets.model_set import ModelSet
from marlguard.streams.errors import UsageError
from marlguard.streams.transport import alive

logger = logging.getLogger(__name__)

COMPONENT = "score-lane"  # on liveliness (alive/score-lane/<instance>): subscribed, so ready
BACKLOG_S = 60.0  # after a stop, how long the lane goes on scoring what it has already received


class ScoreLaneService(DetectorService):
    """Scores every full-lane model of ``models`` (less ``leave_out``: the models a detector's online lane
    scores) on the steps of the shards ``cfg`` names, and publishes their scores records; no verdicts."""

    def __init__(self, session, models: ModelSet, cfg: ServiceConfig, out=None, leave_out: tuple[str, ...] = ()):
        kept = {n: m for n, m in models.models.items() if n not in leave_out}
        cfg = dataclasses.replace(cfg, lanes="full", full_lane="thread", learn_dir=None)
        super().__init__(session, dataclasses.replace(models, models=kept), cfg, out)
        if self.full is None:
            self.close()
            raise UsageError(f"model set {models.id} has no model beyond its fast lane"
                             f"{' and ' + ', '.join(leave_out) if leave_out else ''}: a score lane has nothing to score")

    def _announce(self, shards: list[int]):
        return alive.declare_component(self.session, COMPONENT, self.cfg.instance)

    def _score(self, batch: list) -> None:
        x, mask = self.tracker.windows([(b[0], b[1].t) for b in batch])
        self.full.submit(block_of(batch, x, mask))

    def failed(self) -> bool:
        return self.full is not None and self.full.failed is not None

    def status_line(self) -> str:
        rejects = ", ".join(f"{k} {v}" for k, v in sorted(self.sub.rejects.items())) or "none"
        return (f"{len(self.tracker.open)} open episodes, rejects: {rejects}, {self.sub.pending()} messages queued "
                f"(peak {self.sub.take_peak_pending()}) | {self.full.line()}")

    def run(self, should_stop=lambda: False, idle_exit_s: float | None = None) -> None:
        """As the detector's loop; once asked to stop, the steps already received are still scored (up to
        ``BACKLOG_S``): a lane that lags behind a detector that stopped catches up rather than drop them."""
        super().run(should_stop, idle_exit_s)
        deadline = time.monotonic() + BACKLOG_S
        while (self.sub.pending() or self._pending) and time.monotonic() < deadline and not self.failed():
            self._take(self.sub.get_batch(timeout_s=0.0))
            self.flush()
