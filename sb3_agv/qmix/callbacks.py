"""The progress bar of episode-based fleet training (periodic evaluation is
:class:`sb3_agv.evaluation.FleetEvalCallback`).

It is an ordinary SB3 :class:`~stable_baselines3.common.callbacks.BaseCallback`; it reads the
model's episode counter (``model._episode_num``) because QMIX budgets are counted in episodes.
"""

from __future__ import annotations

import warnings

from stable_baselines3.common.callbacks import BaseCallback

try:
    from tqdm import TqdmExperimentalWarning
    from tqdm.rich import tqdm
except ImportError:  # rich or tqdm missing: the progress bar raises when asked for
    tqdm = None


class EpisodeProgressBar(BaseCallback):
    """A tqdm/rich progress bar over the training budget, in episodes or in env steps.

    ``QMIX.learn(progress_bar=True)`` adds one; it counts episodes when the budget is
    ``total_episodes`` and env steps when it is ``total_timesteps``.
    """

    def __init__(self):
        super().__init__()
        if tqdm is None:
            raise ImportError("the progress bar needs tqdm and rich: pip install tqdm rich")
        self._done = 0

    def _progress(self) -> int:
        if self.model._total_episodes is not None:
            return self.model._episode_num
        return self.model.num_timesteps

    def _on_training_start(self) -> None:
        if self.model._total_episodes is not None:
            total, unit = self.model._total_episodes - self.model._episode_num, "episodes"
        else:
            total, unit = self.model._total_timesteps - self.model.num_timesteps, "steps"
        self._done = self._progress()
        with warnings.catch_warnings():  # tqdm.rich calls itself experimental; SB3 hides that too
            warnings.simplefilter("ignore", TqdmExperimentalWarning)
            self.pbar = tqdm(total=total, unit=unit)

    def _on_step(self) -> bool:
        progress = self._progress()
        if progress != self._done:
            self.pbar.update(progress - self._done)
            self._done = progress
        return True

    def _on_training_end(self) -> None:
        self._on_step()
        self.pbar.refresh()
        self.pbar.close()
