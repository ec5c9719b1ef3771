"""``newtonpf compare``: learned agents against the Newton controllers, in independent, resumable cells.

**Cells.** A comparison is a list of :class:`Cell`: env x method x training seed
(x safety filter, for learned methods). A *controller* cell only evaluates; a
*trained* cell trains with :func:`agents.training.train_any` into
``OUT/runs/<cell>``, then evaluates its best validation checkpoint; a
*pretrained* cell evaluates a shipped agent (``agents/pretrained``). Every cell
evaluates on the same test scenes, episode ``i`` seeded ``test_seed + i``
(:mod:`agents.seeds`: training, validation and test seeds never overlap).

**Controllers.** The Newton controllers keep their own velocity damper, so the
safety filter is for learned methods only:

| name | controller | lookahead | gains |
|---|---|---|---|
| ``newton`` | Newton | 16 waypoints | margin |
| ``newton_reactive`` | Newton | none | margin |
| ``newton_paper`` | Newton | none | paper (the published controller) |
| ``gradient`` | gradient descent | none | margin |
| ``momentum`` | momentum | none | margin |

**Persistence.** A finished cell is written to ``OUT/cells/<key>.json`` at once
(atomically), with its settings and library versions; the file name holds
everything its result depends on (episodes, test seed, training budget), so a
rerun of the same command skips it and a rerun with other settings never mixes
it in (a shipped agent's name also holds a digest of its model, so a re-shipped agent is
scored again; after a change of the code, start a new ``OUT``). A cell that raises
is written as ``"status": "failed"`` with its error and traceback; the others go
on, and a rerun tries it again. A trained cell's run
folder is resumable itself (``newtonpf train``), so a killed training loses only
the steps since its last checkpoint.

**Backends.** ``local``: one process per cell in a pool of ``workers`` processes
(with one worker, in this process). ``ray``: each cell is a Ray task
(``num_cpus=1``) on the cluster at ``ray_address``, or on a local Ray instance
of ``workers`` CPUs without one; the results come back to ``OUT`` on the driver
(a trained cell's run folder stays on the node that trained it). Every node
needs this package installed, as on the driver. A cell's figures do not depend
on the backend; its decision times do, like any timing.

**Progress.** One bar over the cells, and one per running cell: its training
steps (read from its run's last checkpoint), then its test episodes.
"""

from __future__ import annotations

import json
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from agents.seeds import TEST_SEED
from agents.training import _write_json
from controllers._validation import check_positive_int

#: The controllers ``--controllers`` accepts: ``(controller, lookahead, gains)`` each (module docstring).
CONTROLLER_METHODS: dict[str, tuple[str, int, str]] = {
    "newton": ("newton", 16, "margin"),
    "newton_reactive": ("newton", 0, "margin"),
    "newton_paper": ("newton", 0, "paper"),
    "gradient": ("gradient", 0, "margin"),
    "momentum": ("momentum", 0, "margin"),
}
#: ``--safety-filter`` settings: which filter states the learned cells run in.
FILTER_MODES = {"off": (False,), "on": (True,), "both": (False, True)}
BACKENDS = ("local", "ray")
#: Test episodes per cell by default: the README's main command fits in 10 minutes on 2 cores.
DEFAULT_EPISODES = 200
#: Algorithms whose training takes no safety filter and no validation interval (they validate every round).
IMITATION_AND_WAYPOINT = ("bc", "dagger", "waypoint")
#: The shipped agent that ``ppo_from_dagger`` cells fine-tune.
INIT_AGENT = "dagger-medium"
#: Seconds between two reads of a training run's checkpoint for its progress bar.
POLL_S = 2.0


@dataclass(frozen=True)
class Cell:
    """One independent unit of a comparison.

    Attributes:
        env_id: One of our registered ids.
        method: A key of :data:`CONTROLLER_METHODS`, or an algorithm of :data:`agents.training.ALGOS`.
        seed: The training seed (the card's, for a shipped agent; 0 for a controller).
        safety_filter: Whether, and behind which, :class:`~gym_newtonpf.safety_filter.SafetyFilter` the agent acts:
            a :func:`~agents.evaluation.safety_filter_setting` (``True`` is the scale, ``"project"`` the projecting
            filter, which only a shipped agent trained behind it gets).
        pretrained: The shipped agent's name, for a pretrained cell.
    """

    env_id: str
    method: str
    seed: int = 0
    safety_filter: bool | str = False
    pretrained: str | None = None

    @property
    def kind(self) -> str:
        """``"controller"``, ``"pretrained"`` or ``"trained"``."""
        if self.method in CONTROLLER_METHODS:
            return "controller"
        return "pretrained" if self.pretrained is not None else "trained"

    @property
    def key(self) -> str:
        """A file-name-safe identifier of the cell alone (without the run's settings)."""
        name = self.env_id.split("/")[-1]
        source = f"pretrained-{self.pretrained}" if self.pretrained else f"s{self.seed}"
        suffix = {False: "", True: "_filter", "project": "_project"}[self.safety_filter]
        return f"{name}_{self.method}_{source}{suffix}"


@dataclass(frozen=True)
class Settings:
    """What every cell of a comparison shares.

    Attributes:
        episodes: Test episodes per cell.
        test_seed: Seed of the first test episode (at least :data:`agents.seeds.TEST_SEED`).
        steps: Training budget in env steps of the trained cells: one for all, or one per algorithm
            (``{"ppo": 300000, "sac": 50000}``: an algorithm left out takes its config's); each config's own
            if ``None``. ``waypoint`` reads its budget (training scenes) from its config.
        eval_episodes: Validation episodes of each validation during training.
        eval_freq: Env steps between validations during training; a twentieth of each run if ``None``.
    """

    episodes: int = DEFAULT_EPISODES
    test_seed: int = TEST_SEED
    steps: int | dict[str, int] | None = None
    eval_episodes: int = 50
    eval_freq: int | None = None

    def __post_init__(self) -> None:
        check_positive_int("episodes", self.episodes)
        check_positive_int("test_seed", self.test_seed, minimum=TEST_SEED)
        if isinstance(self.steps, dict):
            from agents.training import ALGOS

            for algo, steps in self.steps.items():
                if algo not in ALGOS:
                    raise ValueError(f"steps names algorithms of {', '.join(ALGOS)}, got {algo!r}")
                if algo == "waypoint":
                    raise ValueError("waypoint takes no steps: its budget is its config's n_scenes")
                check_positive_int(f"steps[{algo!r}]", steps)
        elif self.steps is not None:
            check_positive_int("steps", self.steps)
        check_positive_int("eval_episodes", self.eval_episodes)
        if self.eval_freq is not None:
            check_positive_int("eval_freq", self.eval_freq)

    def budget(self, algo: str) -> int | None:
        """The training budget of ``algo`` [env steps]; ``None``: its config's."""
        if algo == "waypoint":
            return None
        return self.steps.get(algo) if isinstance(self.steps, dict) else self.steps

    def tag(self, cell: Cell) -> str:
        """The part of a cell's file name that its settings decide."""
        tag = f"n{self.episodes}_t{self.test_seed}"
        if cell.kind == "pretrained":
            tag += f"_{_model_digest(cell.pretrained)}"
        if cell.kind == "trained":
            tag += f"_{self.training_tag(cell)}"
        return tag

    def training_tag(self, cell: Cell) -> str:
        """What a trained cell's training depends on: budget, validation, and the fine-tuned start, if any.

        The validation interval counts only where the training uses it (RL); imitation validates every round.
        """
        budget = self.budget(cell.method)
        tag = f"steps{budget if budget is not None else 'config'}_v{self.eval_episodes}"
        if self.eval_freq is not None and cell.method not in IMITATION_AND_WAYPOINT:
            tag += f"_f{self.eval_freq}"
        if cell.method == "ppo_from_dagger":
            tag += f"_init{_model_digest(INIT_AGENT)}"
        return tag


def _model_digest(name: str | None) -> str:
    """The first 8 hex digits of a shipped agent's model.zip SHA-256: a re-shipped agent is a new cell."""
    import hashlib

    from agents.loading import PRETRAINED_DIR

    return hashlib.sha256((PRETRAINED_DIR / str(name) / "model.zip").read_bytes()).hexdigest()[:8]


def read_shipped_card(name: str) -> dict[str, Any]:
    """The ``card.json`` of the shipped agent ``name`` (:mod:`agents.pretrained` writes it)."""
    from agents.loading import PRETRAINED_DIR

    card: dict[str, Any] = json.loads((PRETRAINED_DIR / name / "card.json").read_text())
    return card


def shipped_agents() -> dict[tuple[str, str], list[dict[str, Any]]]:
    """The shipped agents' cards by ``(env_id, algo)``, in name order (one algorithm may ship behind either filter)."""
    from agents.loading import pretrained_names

    cards: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for name in pretrained_names():
        card = read_shipped_card(name)
        cards.setdefault((card["env_id"], card["algo"]), []).append(card)
    return cards


def build_cells(
    envs: Sequence[str],
    agents: Sequence[str] | None,
    controllers: Sequence[str],
    seeds: Sequence[int] = (0,),
    safety_filter: str = "off",
    pretrained: bool = False,
) -> list[Cell]:
    """Every cell of a comparison, in a fixed order: per env, the controllers, then the learned methods.

    Args:
        envs: Our env ids.
        agents: Algorithms of :data:`agents.training.ALGOS`. With ``pretrained``, ``None`` takes every
            shipped agent of each env; a named algorithm needs a shipped agent on every env. Without it,
            ``None`` means no learned cells.
        controllers: Keys of :data:`CONTROLLER_METHODS`.
        seeds: Training seeds of the trained cells (a shipped agent has its card's).
        safety_filter: A key of :data:`FILTER_MODES`, for the learned cells. A shipped agent that trained
            behind the filter (its card says so) is scored behind it also when this is ``"off"``, and one that
            trained behind the projecting filter is scored behind that one wherever a filter is on.
        pretrained: Evaluate the shipped agents instead of training.

    Raises:
        ValueError: Naming the bad value and the valid ones.
    """
    from agents.training import ALGOS, MAX_SEED
    from gym_newtonpf import ENV_IDS

    if not envs:
        raise ValueError("envs must name at least one env")
    for env_id in envs:
        if env_id not in ENV_IDS:
            raise ValueError(f"--envs takes our ids ({', '.join(ENV_IDS)}), got {env_id!r}")
    for name in controllers:
        if name not in CONTROLLER_METHODS:
            raise ValueError(f"--controllers takes {', '.join(CONTROLLER_METHODS)}, got {name!r}")
    for algo in agents or ():
        if algo not in ALGOS:
            raise ValueError(f"--agents takes {', '.join(ALGOS)}, got {algo!r}")
    if safety_filter not in FILTER_MODES:
        raise ValueError(f"--safety-filter takes {', '.join(FILTER_MODES)}, got {safety_filter!r}")
    if not seeds:
        raise ValueError("seeds must hold at least one training seed")
    for seed in seeds:
        check_positive_int("seed", seed, minimum=0)
        if seed > MAX_SEED:
            raise ValueError(f"training seeds must be in [0, {MAX_SEED}], got {seed}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct, got {list(seeds)}")
    shipped = shipped_agents() if pretrained else {}
    cells: list[Cell] = []
    for env_id in envs:
        cells += [Cell(env_id, name) for name in dict.fromkeys(controllers)]
        if pretrained:
            algos = list(dict.fromkeys(agents)) if agents is not None else [a for e, a in shipped if e == env_id]
            for algo in algos:
                cards = shipped.get((env_id, algo))
                if cards is None:
                    offered = ", ".join(f"{a} on {e}" for e, a in sorted(shipped)) or "none"
                    raise ValueError(f"no shipped {algo} agent for {env_id}; shipped: {offered}")
                for card in cards:
                    cells += shipped_cells(env_id, algo, card, safety_filter)
        else:
            for algo in dict.fromkeys(agents or ()):
                for seed in seeds:
                    for flag in FILTER_MODES[safety_filter]:
                        cells.append(Cell(env_id, algo, int(seed), flag))
    return cells


def shipped_cells(env_id: str, algo: str, card: dict[str, Any], safety_filter: str) -> list[Cell]:
    """The cells of one shipped agent under ``--safety-filter safety_filter`` (:func:`build_cells`)."""
    from agents.evaluation import safety_filter_setting

    trained_behind = safety_filter_setting(card.get("safety_filter", False))
    # Under "off", an agent shipped from behind a filter is scored behind it: without it, it is a policy it never
    # was. "both" still scores it both ways, for those who ask; "on" is the filter it trained behind.
    flags = (True,) if trained_behind and safety_filter == "off" else FILTER_MODES[safety_filter]
    settings = dict.fromkeys(trained_behind if flag and trained_behind else flag for flag in flags)
    return [Cell(env_id, algo, int(card["seed"]), setting, card["name"]) for setting in settings]


def cell_path(out: Path, cell: Cell, settings: Settings) -> Path:
    """Where ``cell``'s result lives in ``out``."""
    return out / "cells" / f"{cell.key}_{settings.tag(cell)}.json"


def run_folder(out: Path, cell: Cell, settings: Settings) -> Path:
    """A trained cell's ``newtonpf train`` folder, named by the cell and what its training depends on alone.

    The test settings stay out of it, so that scoring on more episodes reuses the run. The safety filter
    stays in (it is in the cell's key): imitation trains without it, but a cell scored with and one without
    may run at once, and two trainings must never share a folder.
    """
    return out / "runs" / f"{cell.key}_{settings.training_tag(cell)}"


Reporter = Callable[[str, str, int, int | None], None]


def _training_progress(folder: Path) -> tuple[int, int | None]:
    """Env steps (or scenes) a run in ``folder`` has checkpointed, and its budget (``None`` if unknown).

    The RL and imitation runs count env steps in ``checkpoint/state.json``; the learned waypoints count the
    training scenes of their saved outcome chunks, an ensemble's members' included
    (:func:`agents.waypoints.train_waypoints`).
    """
    try:
        config = json.loads((folder / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        config = {}
    if config.get("algo") == "waypoint":
        from agents.waypoints import scenes_done

        hyper = config.get("hyperparams", {})
        if hyper.get("n_scenes") is None:
            return scenes_done(folder), None
        scenes = int(float(hyper["n_scenes"]))
        return scenes_done(folder, scenes), scenes * int(hyper.get("ensemble", 1))
    try:
        state = json.loads((folder / "checkpoint" / "state.json").read_text())
    except (OSError, json.JSONDecodeError):
        state = {}
    done = int(state.get("timesteps", state.get("steps", 0)))
    total = config.get("steps")
    return done, int(total) if total is not None else None


def _train_cell(cell: Cell, settings: Settings, folder: Path, report: Reporter | None) -> dict[str, Any]:
    from agents.training import train_any

    stop = threading.Event()

    def poll() -> None:
        # Training reports nothing outward; its checkpoints say how far it got.
        while not stop.wait(POLL_S):
            done, total = _training_progress(folder)
            if report is not None:
                report(cell.key, "training", done, total)

    poller = threading.Thread(target=poll, daemon=True)
    poller.start()
    try:
        steps = settings.budget(cell.method)
        init = None
        if cell.method == "ppo_from_dagger":
            from agents.loading import PRETRAINED_DIR

            # The fine-tuning starts from the shipped DAgger learner: a cell trains one algorithm.
            init = PRETRAINED_DIR / INIT_AGENT / "model.zip"
        result = train_any(
            cell.method,
            cell.env_id,
            cell.seed,
            folder,
            steps=steps,
            safety_filter=cell.safety_filter if cell.method not in IMITATION_AND_WAYPOINT else False,
            eval_episodes=settings.eval_episodes,
            eval_freq=settings.eval_freq if cell.method not in IMITATION_AND_WAYPOINT else None,
            init=init,
            progress=False,
        )
    finally:
        stop.set()
        poller.join()
    metrics_path = folder / "metrics.json"
    metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else []
    config = json.loads((folder / "config.json").read_text())
    return {"result": result, "metrics": metrics, "steps": config.get("steps"), "folder": str(folder)}


def execute_cell(cell: Cell, settings: Settings, out: str, report: Any = None) -> dict[str, Any]:
    """Run one cell to its result document; never raises (a failure is recorded in the document).

    Args:
        cell: The cell.
        settings: The comparison's settings.
        out: The comparison's folder (trained cells train in ``out/runs``).
        report: ``None``, a callable ``(key, stage, done, total)``, or a queue (``put``) that receives
            those tuples.
    """
    from agents.evaluation import evaluate
    from agents.training import library_versions

    def send(key: str, stage: str, done: int, total: int | None) -> None:
        if hasattr(report, "put"):
            report.put((key, stage, done, total))
        elif report is not None:
            report(key, stage, done, total)

    start = time.perf_counter()
    document = {**_failed_document(cell, settings, None), "versions": library_versions()}
    try:
        agent: str | None = None
        if cell.kind == "trained":
            training = _train_cell(cell, settings, run_folder(Path(out), cell, settings), send)
            document["training"] = training
            agent = str(Path(training["result"].get("best_model") or training["result"]["model"]))
            if not Path(agent).is_file():
                agent = str(training["result"]["model"])
        elif cell.kind == "pretrained":
            agent = f"pretrained:{cell.pretrained}"
        done = [0]

        def on_episode(_: Any) -> None:
            done[0] += 1
            send(cell.key, "test", done[0], settings.episodes)

        send(cell.key, "test", 0, settings.episodes)
        if agent is None:
            controller, lookahead, gains = CONTROLLER_METHODS[cell.method]
            summary = evaluate(
                cell.env_id,
                controller,
                settings.episodes,
                settings.test_seed,
                progress=False,
                on_episode=on_episode,
                lookahead=lookahead,
                gains=gains,
            )
        else:
            summary = evaluate(
                cell.env_id,
                "agent",
                settings.episodes,
                settings.test_seed,
                progress=False,
                on_episode=on_episode,
                agent=agent,
                safety_filter=cell.safety_filter,
            )
        if summary.get("interrupted"):
            raise KeyboardInterrupt
        document["summary"] = summary
        document["status"] = "done"
    except KeyboardInterrupt:
        raise
    except Exception as error:  # a failed cell is a result: recorded, and the others go on
        document["error"] = f"{type(error).__name__}: {error}"
        document["traceback"] = traceback.format_exc()
    document["wall_s"] = time.perf_counter() - start
    return document


class _Bars:
    """The overall bar and one bar per running cell."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.enabled = enabled
        self.overall = tqdm(total=total, initial=initial, desc="compare", unit="cell", disable=not enabled, position=0)
        self.cells: dict[str, tuple[str, Any]] = {}

    def update(self, key: str, stage: str, done: int, total: int | None) -> None:
        if not self.enabled:
            return
        current = self.cells.get(key)
        if current is None or current[0] != stage:
            if current is not None:
                current[1].close()
            bar = tqdm(total=total, desc=f"{key} {stage}", leave=False, position=len(self.cells) + 1)
            self.cells[key] = (stage, bar)
        bar = self.cells[key][1]
        if total is not None and bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()

    def finish(self, key: str, status: str) -> None:
        current = self.cells.pop(key, None)
        if current is not None:
            current[1].close()
        if self.enabled:
            self.overall.set_postfix_str(f"{key}: {status}")
        self.overall.update(1)

    def close(self) -> None:
        for _, bar in self.cells.values():
            bar.close()
        self.overall.close()


def _drain(queue: Any, bars: _Bars) -> None:
    while True:
        try:
            item = queue.get_nowait() if hasattr(queue, "get_nowait") else queue.get(block=False)
        except Exception:  # queue.Empty, or Ray's Empty: nothing more for now
            return
        bars.update(*item)


def run_comparison(
    out: Path,
    cells: Sequence[Cell],
    settings: Settings,
    backend: str = "local",
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Run every cell of ``cells`` not yet finished in ``out``, then return all their results in order.

    Raises:
        ValueError: For an unknown backend, a bad worker count, or ``ray_address`` with the local backend.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    check_positive_int("workers", workers)
    if ray_address is not None and backend != "ray":
        raise ValueError(f"--ray-address goes with --backend ray, got backend {backend!r}")
    # Absolute: a Ray worker resolves a relative path against its own working folder.
    out = out.resolve()
    (out / "cells").mkdir(parents=True, exist_ok=True)

    def finished(cell: Cell) -> bool:
        path = cell_path(out, cell, settings)
        return path.is_file() and json.loads(path.read_text()).get("status") == "done"

    todo = [cell for cell in cells if not finished(cell)]
    bars = _Bars(len(cells), len(cells) - len(todo), progress)

    def record(cell: Cell, document: dict[str, Any]) -> None:
        _write_json(cell_path(out, cell, settings), document)
        bars.finish(cell.key, document["status"])

    try:
        if backend == "ray":
            _run_ray(out, todo, settings, workers, ray_address, bars, record)
        elif workers == 1:
            for cell in todo:
                record(cell, execute_cell(cell, settings, str(out), bars.update))
        else:
            _run_pool(out, todo, settings, workers, bars, record)
    finally:
        bars.close()
    return [json.loads(cell_path(out, cell, settings).read_text()) for cell in cells]


def _failed_document(cell: Cell, settings: Settings, error: BaseException | None) -> dict[str, Any]:
    """A cell's result document as it stands before the cell succeeds, or after ``error`` ended it."""
    return {
        "cell": asdict(cell),
        "kind": cell.kind,
        "key": cell.key,
        "settings": asdict(settings),
        "status": "failed",
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "training": None,
        "summary": None,
    }


def _run_pool(
    out: Path,
    todo: Sequence[Cell],
    settings: Settings,
    workers: int,
    bars: _Bars,
    record: Callable[[Cell, dict[str, Any]], None],
) -> None:
    import multiprocessing

    # Spawned, not forked: a fork of a process that runs threads (torch's, numba's, tqdm's monitor) can inherit a
    # held lock and hang; the suite did, once another test had started torch.
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        queue = manager.Queue()
        # Not a with-block: leaving one waits for every queued cell, so a Ctrl-C would run them all and lose them.
        pool = ProcessPoolExecutor(workers, mp_context=context)
        futures: dict[Future[dict[str, Any]], Cell] = {
            pool.submit(execute_cell, cell, settings, str(out), queue): cell for cell in todo
        }
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                _drain(queue, bars)
                for future in done:
                    try:
                        document = future.result()
                    except BrokenProcessPool as error:
                        # A worker died (out of memory, killed): every pending future fails with it, most of them
                        # never started. Keep what finished and stop; a rerun goes on from there.
                        raise RuntimeError(
                            f"a worker process died ({error}); the finished cells are kept in {out / 'cells'}, "
                            "rerun the same command to go on"
                        ) from error
                    record(futures[future], document)
        finally:
            pool.shutdown(wait=not pending, cancel_futures=True)


def _run_ray(
    out: Path,
    todo: Sequence[Cell],
    settings: Settings,
    workers: int,
    ray_address: str | None,
    bars: _Bars,
    record: Callable[[Cell, dict[str, Any]], None],
) -> None:
    try:
        import ray
        from ray.util.queue import Queue
    except ImportError as error:
        raise ValueError("--backend ray needs Ray: pip install 'gym-newtonpf[ray]'") from error
    started = not ray.is_initialized()
    if started:
        if ray_address is not None:
            ray.init(address=ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        queue = Queue()
        task = ray.remote(num_cpus=1)(execute_cell)
        refs = {task.remote(cell, settings, str(out), queue): cell for cell in todo}
        while refs:
            ready, _ = ray.wait(list(refs), num_returns=1, timeout=0.5)
            _drain(queue, bars)
            for ref in ready:
                cell = refs.pop(ref)
                try:
                    document = ray.get(ref)
                except Exception as error:  # the task's worker died
                    document = _failed_document(cell, settings, error)
                record(cell, document)
        _drain(queue, bars)
    finally:
        if started:
            ray.shutdown()


def write_outputs(
    out: Path, documents: Sequence[dict[str, Any]], settings: Settings, sweep: Path | None = None, gif: bool = True
) -> dict[str, Path]:
    """``comparison.json``, ``comparison.md`` and the pictures (:mod:`agents.comparison_plots`) in ``out``."""
    from agents.comparison_plots import write_plots
    from agents.comparison_report import build_rows, format_markdown

    rows = build_rows(documents)
    paths = {"json": out / "comparison.json", "markdown": out / "comparison.md"}
    _write_json(paths["json"], {"settings": asdict(settings), "rows": rows, "cells": list(documents)})
    paths["markdown"].write_text(format_markdown(rows, asdict(settings)))
    return {**paths, **write_plots(out, documents, rows, sweep, gif)}
