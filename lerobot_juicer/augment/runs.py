"""The coordinator side of an interrupt-safe, resumable run whose episodes are keyed by an integer.

`juicer-augment backward` keys episodes by candidate index, `juicer-augment harvest` by rollout index; both
use helper modules of `demos` for the rest: every episode is a single-episode shard in the work dir
(`shards.WorkDir`, written by `writer.EpisodeShardWriter`), the dataset at ROOT is always the kept episodes of
the gap-free prefix of resolved keys in key order (`shards.SeedPlan`, whose "seed" is our key), and
publishing swaps in a merged next version atomically (`shards.publish`). So Ctrl-C or a kill leaves ROOT with
complete episodes only, and `--resume` goes on without repeating a key. `KeyedRun` is the part of
`demos._run` that does not depend on what an episode is: the checks before writing, the compatibility of a
resumed run's settings, collecting earlier results, publishing, and the final summary.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path

from lerobot_juicer.augment.shards import (
    JuicerDataError,
    SeedPlan,
    WorkDir,
    dataset_exists,
    publish,
    read_sidecar,
)
from lerobot_juicer.augment.writer import write_json_atomic


def output_root(root: str | None, repo_id: str) -> Path:
    from lerobot.utils.constants import HF_LEROBOT_HOME

    return Path(root).expanduser().absolute() if root else (HF_LEROBOT_HOME / repo_id).absolute()


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C."""


def _raise_terminated(signum, frame):
    raise Terminated()


class KeyedRun:
    """One run writing ROOT: `open()`, then `publish()` as results come, then `finish()`.

    Results are dicts with at least "seed" (the key, as `shards` expects) and "kept". In the sidecar
    (`meta/<sidecar_name>`) the key is written as `key_name`.
    """

    def __init__(self, tool: str, root: Path, repo_id: str, config: dict, sidecar_name: str, key_name: str,
                 resume: bool, publish_every: float = 60.0):
        self.tool, self.root, self.repo_id, self.config = tool, Path(root), repo_id, config
        self.sidecar_name, self.key_name, self.resume = sidecar_name, key_name, resume
        self.publish_every = publish_every
        self.work = WorkDir(self.root)
        self.published: list[dict] = []
        self._last = time.monotonic()

    # --- results <-> sidecar records ---------------------------------------------------------------------------

    def to_record(self, r: dict) -> dict:
        out = {self.key_name: int(r["seed"])}
        out.update({k: v for k, v in r.items() if k not in ("seed", "wall_s")})
        return out

    def from_record(self, rec: dict) -> dict:
        r = {k: v for k, v in rec.items() if k not in (self.key_name, "episode_index")}
        r["seed"] = int(rec[self.key_name])
        return r

    def read_sidecar(self) -> dict | None:
        return read_sidecar(self.root, self.sidecar_name) if dataset_exists(self.root) else None

    # --- start ---------------------------------------------------------------------------------------------

    def check_compatible(self, existing: dict, where: Path) -> None:
        keys = sorted(set(existing) | set(self.config))
        diffs = [f"{k}: {existing.get(k)!r} there, {self.config.get(k)!r} now" for k in keys
                 if existing.get(k) != self.config.get(k)]
        if diffs:
            raise JuicerDataError(f"--resume with settings that differ from {where}: " + "; ".join(diffs)
                                  + ". Use the same options, or another --root.")

    def open(self) -> dict[int, dict]:
        """Check ROOT and the work dir, take the lock, and return the results known so far (key -> result)."""
        root, work = self.root, self.work
        if not self.resume:
            if dataset_exists(root):
                sc = read_sidecar(root, self.sidecar_name)
                n = len(sc["episodes"]) if sc else "?"
                raise JuicerDataError(f"{root} already holds a dataset ({n} episodes). Pass --resume to continue "
                                      "it, or choose another --root/--repo-id, or delete it. Nothing was written.")
            if root.exists():
                raise JuicerDataError(f"{root} already exists (not a finished dataset). Choose another --root, "
                                      "or delete it.")
            if work.exists():
                raise JuicerDataError(f"an interrupted run left {work.path}: pass --resume to continue it, or "
                                      "delete it.")
        work.lock()
        try:
            work.recover()
            sidecar = self.read_sidecar()
            if root.exists() and sidecar is None:
                raise JuicerDataError(f"{root} exists but was not written by `juicer-augment {self.tool}` (no "
                                      f"meta/{self.sidecar_name}); choose another --root.")
            if sidecar is not None:
                self.check_compatible(sidecar["config"], root)
            cfg_path = work.path / "config.json"
            if cfg_path.exists():
                self.check_compatible(json.loads(cfg_path.read_text()), work.path)
            work.create()
            work.clean_tmp()
            write_json_atomic(cfg_path, self.config)
        except BaseException:
            self.close(remove_if_empty=True)
            raise
        self.published = [self.from_record(e) for e in sidecar["episodes"]] if sidecar else []
        done = {r["seed"]: r for r in (self.from_record(t) for t in (sidecar["tried"] if sidecar else []))}
        published = {r["seed"] for r in self.published}
        for key, r in work.scan().items():
            if key in published:  # merged already (killed before its shard was removed)
                shutil.rmtree(work.shard(key), ignore_errors=True)
                continue
            done.setdefault(key, r)
        return done

    # --- publishing ----------------------------------------------------------------------------------------

    def publish(self, plan: SeedPlan, make_sidecar: Callable[[list[dict], list[dict]], dict],
                force: bool = False) -> None:
        """Merge the kept episodes of `plan`'s resolved prefix that ROOT lacks. `make_sidecar(episodes, tried)`
        gets sidecar records (episodes in dataset order, then every resolved result up to the last one kept)."""
        work = self.work
        work.recover()
        sc_now = self.read_sidecar()
        pub = [self.from_record(e) for e in sc_now["episodes"]] if sc_now else []
        self.published = pub
        kept = plan.kept_prefix()
        if [r["seed"] for r in kept[: len(pub)]] != [r["seed"] for r in pub]:
            raise JuicerDataError(f"{self.root}'s episodes {[r['seed'] for r in pub]} are not the first kept "
                                  f"{self.key_name}s of this run; was it written with other settings?")
        new = kept[len(pub):]
        if not new and not force:
            return
        if not force and time.monotonic() - self._last < self.publish_every:
            return
        for r in pub:  # merged already; a kill may have left their shards behind
            shutil.rmtree(work.shard(r["seed"]), ignore_errors=True)
        episodes = [{"episode_index": i, **self.to_record(r)} for i, r in enumerate(kept)]
        tried = [self.to_record(r) for r in plan.sidecar_tried()]
        publish(work, self.repo_id, make_sidecar(episodes, tried), [work.shard(r["seed"]) for r in new],
                sidecar_name=self.sidecar_name)
        self.published = kept
        self._last = time.monotonic()

    def safe_publish(self, plan: SeedPlan, make_sidecar) -> None:
        """Publish what is complete while handling an interrupt or error; a failure here is reported, not
        raised (the work dir keeps everything, --resume merges it)."""
        try:
            self.publish(plan, make_sidecar, force=True)
        except BaseException as e:  # noqa: BLE001
            print(f"juicer-augment {self.tool}: could not merge the finished episodes ({type(e).__name__}: {e}); "
                  "they are kept in the work dir, --resume merges them", file=sys.stderr)

    def drive(self, plan: SeedPlan, make_sidecar, work_fn: Callable[[], None]) -> str:
        """Run `work_fn()` (which records and resolves keys of `plan`) with Ctrl-C / SIGTERM handling and
        publishing; returns the status: done, capped, interrupted (a failure re-raises after publishing)."""
        old_term = signal.signal(signal.SIGTERM, _raise_terminated)
        status = "done"
        try:
            work_fn()
        except KeyboardInterrupt:
            status = "interrupted"
        except BaseException:
            self.safe_publish(plan, make_sidecar)
            if not self.work.scan() and not dataset_exists(self.root):  # nothing recorded: leave nothing
                self.work.remove()
            raise
        finally:
            signal.signal(signal.SIGTERM, old_term)
        if status == "done" and not plan.finished():
            status = "capped"
        if status == "interrupted":
            self.safe_publish(plan, make_sidecar)
        else:
            self.publish(plan, make_sidecar, force=True)
        return status

    # --- end -------------------------------------------------------------------------------------------------

    def finish(self, status: str) -> list[dict]:
        """Leave the work dir only for an interrupted run; return ROOT's episodes."""
        self.work.recover()
        sc = self.read_sidecar()
        published = sc["episodes"] if sc else []
        if status in ("done", "capped"):
            self.work.remove()  # everything is in ROOT (episodes, and what was tried, in its sidecar)
        else:
            self.close()
        if status == "interrupted":
            print(f"juicer-augment {self.tool}: interrupted; {self.root} holds {len(published)} complete episodes. "
                  "Run the same command with --resume to continue.", file=sys.stderr)
        return published

    def close(self, remove_if_empty: bool = False) -> None:
        if remove_if_empty and self.work.exists() and not (self.work.path / "config.json").exists() \
                and not self.work.scan():  # only the lock file: this call created the work dir
            self.work.remove()
        else:
            self.work.unlock()
