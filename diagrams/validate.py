"""Monte Carlo validation: many samples of a randomized scenario, on this
machine's cores or a Ray cluster, with nothing lost.

``closerange validate SCENARIO --samples N [--seed S] --out DIR`` runs the
samples with seeds S .. S+N-1 of the scenario's ``randomize:`` section
(``closerange.diagrams.randomize``). Each sample builds its own diagram from
(scenario, seed) in a worker (pydrake diagrams do not pickle), simulates it
headless and returns plain numbers: the diagram module's
``metrics(log, scenario, timing) -> dict[str, float]`` plus the sample's
wall, CPU and build times.

The diagram-module interface (``closerange.diagrams.<name>``):
  * ``metrics(log, scenario, timing)``: per-sample numbers from the log
    (the ``log.npz`` dict), the sampled scenario and the run's timing
    (``build_time_s``, ``wall_time_s``, ``cpu_time_s``, ``sim_time_s``).
    Keys named ``event_*`` are 0/1 outcomes (NaN: not applicable) and get
    a rate with a confidence bound in the report; ``*_delay_s`` keys get a
    histogram.
  * ``METRICS_WORST`` (optional): the key the progress bar and the
    report's worst samples rank by, largest first (default: the first key).
  * ``HEADLESS_BUILD = True`` (optional): ``build(scenario, None)`` builds
    without any Meshcat drawing; otherwise each worker makes one Meshcat
    (localhost) and reuses it.

Outputs in ``DIR``:
  * ``run.json``: the arguments that identify the run (the scenario's
    resolved YAML and its hash, the duration); a rerun with other ones is
    refused, a rerun with the same ones resumes.
  * ``results.jsonl``: one JSON record per finished attempt, appended and
    flushed as it arrives: ``seed``, ``status`` ("ok", "error"),
    ``attempt``, ``metrics`` or ``error``, timings, host and pid. A sample
    that raises, times out or whose worker dies is recorded with its error
    and retried once; a rerun skips every seed that is done (ok, or failed
    on every attempt).
  * ``report.html`` and its PNGs (``closerange.diagrams.validation_report``).

Interrupting (Ctrl-C) stops the workers; every finished sample is already
on disk, and the same command resumes.
"""

import dataclasses
import hashlib
import json
import math
import multiprocessing
import os
import signal
import socket
import sys
import time
import traceback
from multiprocessing.connection import wait
from pathlib import Path

from closerange.systems.common.config import ConfigError

RESULTS_FILE = "results.jsonl"
RUN_FILE = "run.json"
#: Attempts per sample: the first and one retry.
DEFAULT_RETRIES = 1
#: Samples a worker process runs before a fresh one replaces it (see
#: LocalBackend: building the monitor's diagram leaks memory).
DEFAULT_SAMPLES_PER_WORKER = 8


@dataclasses.dataclass
class ValidationSetup:
    """What identifies a validation run (written to run.json).

    Attributes:
      scenario: the scenario as given (name or path), for replay commands.
      diagram: the diagram module's name.
      scenario_yaml: the scenario resolved to one YAML (base chain applied,
        ``randomize:`` kept): what every worker loads.
      scenario_sha256: hash of scenario_yaml and duration.
      duration: [s] simulated time per sample.
    """

    scenario: str
    diagram: str
    scenario_yaml: str
    scenario_sha256: str
    duration: float


def prepare(scenario_arg, duration=None):
    """Loads and checks the randomized scenario. Returns (module,
    ValidationSetup). Raises ConfigError naming what is wrong."""
    from pydrake.common.yaml import yaml_dump_typed

    from closerange.diagrams.scenario import (
        load_scenario,
        resolve_scenario_path,
        set_duration,
    )

    path = resolve_scenario_path(scenario_arg)
    module, scenario = load_scenario(path)
    if scenario.randomize.is_empty():
        raise ConfigError(
            f"{path}: has no randomize: section; validation draws its "
            "samples from one (see docs/validation.md)"
        )
    if not callable(getattr(module, "metrics", None)):
        raise ConfigError(
            f"{path}: diagram {scenario.diagram!r} has no metrics(log, "
            "scenario, timing) function, so its samples cannot be judged"
        )
    if duration is not None:
        set_duration(scenario, duration)
    text = yaml_dump_typed(scenario)
    digest = hashlib.sha256(
        f"{text}\nduration={scenario.duration!r}".encode()
    ).hexdigest()
    return module, ValidationSetup(
        scenario=str(scenario_arg),
        diagram=scenario.diagram,
        scenario_yaml=text,
        scenario_sha256=digest,
        duration=float(scenario.duration),
    )


# One sample (runs in a worker) ---------------------------------------------

_worker_meshcat = None


def _meshcat_for(module):
    """None for a headless build, else this process's one Meshcat."""
    global _worker_meshcat  # one per worker process, reused by its samples
    if getattr(module, "HEADLESS_BUILD", False):
        return None
    if _worker_meshcat is None:
        from closerange.diagrams.runner import make_meshcat

        _worker_meshcat = make_meshcat(live=False)
    _worker_meshcat.Delete()
    return _worker_meshcat


def simulate_sample(diagram, scenario_yaml, seed, duration):
    """Builds and simulates sample ``seed``; returns (metrics dict, timing
    dict with the drawn ``values``). Raises whatever the sample raises."""
    import tempfile

    from pydrake.systems.analysis import Simulator

    from closerange.diagrams.randomize import sample_scenario, sample_values
    from closerange.diagrams.runner import build_scenario, collect_log
    from closerange.diagrams.scenario import diagram_module
    from closerange.systems.common.config import load_config, validate_config

    module = diagram_module(diagram)
    randomized = load_config(module.Scenario, data=scenario_yaml)
    scenario = validate_config(sample_scenario(randomized, seed))
    scenario.duration = float(duration)
    t0 = time.perf_counter()
    built = build_scenario(module, scenario, _meshcat_for(module))
    simulator = Simulator(built.diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    t1, c1 = time.perf_counter(), time.process_time()
    simulator.AdvanceTo(scenario.duration)
    t2, c2 = time.perf_counter(), time.process_time()
    log = collect_log(built, context)
    if built.finish is not None:
        with tempfile.TemporaryDirectory() as scratch:
            log.update(built.finish(simulator, context, scratch) or {})
    timing = {
        "build_time_s": t1 - t0,
        "wall_time_s": t2 - t1,
        "cpu_time_s": c2 - c1,
        "sim_time_s": float(context.get_time()),
    }
    metrics = module.metrics(log, scenario, timing)
    metrics = {str(k): float(v) for k, v in metrics.items()}
    timing["values"] = _plain(sample_values(randomized, seed))
    return metrics, timing


def _plain(values):
    """The drawn values as JSON numbers, strings and lists."""
    out = {}
    for key, value in values.items():
        if isinstance(value, (list, tuple)):
            out[key] = [float(v) for v in value]
        elif isinstance(value, str):
            out[key] = value
        else:
            out[key] = float(value)
    return out


def run_sample(diagram, scenario_yaml, seed, duration):
    """A worker's task: one sample → a plain record (never raises for the
    sample's own errors; they are the record's ``error``)."""
    record = {
        "seed": int(seed),
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    try:
        metrics, timing = simulate_sample(
            diagram, scenario_yaml, seed, duration
        )
    except Exception as error:  # the sample's failure is a result
        record.update(
            status="error",
            error=_one_line(error),
            traceback=traceback.format_exc(limit=-8)[-4000:],
        )
        return record
    record.update(status="ok", metrics=metrics, **timing)
    return record


def _one_line(error):
    text = str(error).strip().splitlines()
    first = text[0] if text else ""
    return f"{type(error).__name__}: {first}"[:500]


# The results file ------------------------------------------------------------


class ResultsFile:
    """results.jsonl: appended one record per line, flushed to disk at
    once; reading skips a line cut short by a crash."""

    def __init__(self, path):
        self.path = Path(path)

    def read(self):
        records = []
        if not self.path.exists():
            return records
        with open(self.path) as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError:
                    continue  # a line cut short by a crash: not finished
        return records

    def append(self, record):
        # Ctrl-C waits until the record is on disk.
        stop = {signal.SIGINT, signal.SIGTERM}
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
        try:
            self._append(record)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)

    def _append(self, record):
        # A line cut short by a crash has no newline; start on a new line.
        lead = ""
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, "rb") as f:
                f.seek(-1, os.SEEK_END)
                if f.read(1) != b"\n":
                    lead = "\n"
        with open(self.path, "a") as f:
            f.write(lead + json.dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())


def sample_states(records, retries=DEFAULT_RETRIES):
    """{seed: (attempts, done, last record)} from the results' records."""
    states = {}
    for record in records:
        seed = int(record["seed"])
        attempts, done, _ = states.get(seed, (0, False, None))
        if done:
            continue
        attempts += 1
        done = record.get("status") == "ok" or attempts > retries
        states[seed] = (attempts, done, record)
    return states


def final_records(records, seeds, retries=DEFAULT_RETRIES):
    """The last record of each seed in ``seeds`` that is done."""
    states = sample_states(records, retries)
    return [states[s][2] for s in seeds if s in states and states[s][1]]


def _check_run_file(out_dir, setup):
    path = Path(out_dir) / RUN_FILE
    wanted = dataclasses.asdict(setup)
    if path.exists():
        try:
            have = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ConfigError(f"{path}: not a run file ({e})") from e
        if have.get("scenario_sha256") != setup.scenario_sha256:
            raise ConfigError(
                f"--out {out_dir}: holds a validation of another scenario "
                f"or duration ({have.get('scenario')!r}, "
                f"{have.get('duration')} s); use another --out to start "
                "a new one"
            )
        return
    wanted["code_version"] = _code_version()
    path.write_text(json.dumps(wanted, indent=1))


def _code_version():
    """``git describe`` of the closerange checkout, if it is one."""
    import subprocess

    try:
        return subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


# Backends ------------------------------------------------------------------


#: A worker runs one sample per core: numba and BLAS get one thread each.
#: Set in the worker, never in the parent (numba refuses a thread count that
#: changes after its pool started, and the parent may be a test session).
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


def _in_worker_env(task, *args):
    """Runs ``task(*args)`` in a worker process with WORKER_ENV (where the
    user's environment does not set them)."""
    for name, value in WORKER_ENV.items():
        os.environ.setdefault(name, value)
    return task(*args)


def _worker_main(connection, task):
    """A local worker: runs jobs from the parent until told to stop."""
    # Ctrl-C goes to the whole process group: the parent decides, the
    # worker must not die half-way through writing its answer.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            job = connection.recv()
        except EOFError:
            return
        if job is None:
            return
        # "started" starts the sample's clock: a fresh worker first spends
        # seconds importing pydrake.
        connection.send(("started", None))
        connection.send(("done", _in_worker_env(task, *job)))


class LocalBackend:
    """A pool of worker processes on this machine (spawned: a fork of a
    process holding VTK and pydrake state is not safe). Knows which sample
    each worker runs, so a worker that dies or overruns its time is
    charged to that sample alone and replaced. A worker is replaced after
    ``samples_per_worker`` samples: building a monitor diagram leaks
    memory (about 340 MB per sample of the monitor scenario: its cameras'
    renderers are not freed with the diagram), so a long-lived worker
    would run the machine out of memory."""

    name = "local"

    def __init__(
        self,
        workers,
        task=run_sample,
        timeout=None,
        samples_per_worker=DEFAULT_SAMPLES_PER_WORKER,
    ):
        self._n = int(workers)
        self._task = task
        self._timeout = timeout
        self._per_worker = int(samples_per_worker)
        self._context = multiprocessing.get_context("spawn")
        # [process, connection, (seed, started) | None, samples done]
        self._workers = []

    def describe(self):
        return f"local pool of {self._n} worker processes"

    def start(self):
        pass  # workers start with the first jobs

    def _start_worker(self):
        parent, child = self._context.Pipe()
        process = self._context.Process(
            target=_worker_main, args=(child, self._task), daemon=True
        )
        process.start()
        child.close()
        worker = [process, parent, None, 0]
        self._workers.append(worker)
        return worker

    def run(self, jobs, on_record):
        """Runs ``jobs`` ([(seed, args)]); calls ``on_record(record)`` per
        finished attempt, which returns jobs to add (retries)."""
        queue = list(jobs)
        try:
            while queue or any(w[2] for w in self._workers):
                while queue and len(self._workers) < self._n:
                    self._start_worker()
                for worker in self._workers:
                    if worker[2] is None and queue:
                        seed, args = queue.pop(0)
                        worker[1].send(args)
                        # No clock until the worker says it started.
                        worker[2] = (seed, math.inf)
                busy = [w for w in self._workers if w[2]]
                if not busy:
                    continue
                ready = wait(
                    [w[1] for w in busy] + [w[0].sentinel for w in busy],
                    timeout=1.0,
                )
                for worker in busy:
                    process, connection, (seed, started), _ = worker
                    record = None
                    while connection in ready and connection.poll():
                        try:
                            kind, record = connection.recv()
                        except (EOFError, OSError):
                            record = None
                            break
                        if kind == "started":
                            started = time.monotonic()
                            worker[2] = (seed, started)
                        else:
                            break
                    if record is not None:
                        worker[2] = None
                        worker[3] += 1
                        if worker[3] >= self._per_worker:
                            self._stop(worker)
                    elif process.sentinel in ready or not process.is_alive():
                        process.join(timeout=1.0)
                        record = _died(seed, process.exitcode)
                        self._retire(worker)
                    elif (
                        self._timeout is not None
                        and time.monotonic() > started + self._timeout
                    ):
                        record = _timed_out(seed, self._timeout)
                        self._retire(worker, kill=True)
                    if record is not None:
                        queue.extend(on_record(record))
        finally:
            self.close()

    def _stop(self, worker):
        """Lets an idle worker exit (a fresh one takes its place)."""
        process, connection = worker[0], worker[1]
        try:
            connection.send(None)
        except OSError:
            pass
        process.join(timeout=30.0)
        self._retire(worker, kill=True)

    def _retire(self, worker, kill=False):
        process, connection = worker[0], worker[1]
        if kill and process.is_alive():
            process.kill()
            process.join(timeout=5.0)
        connection.close()
        self._workers.remove(worker)

    def close(self):
        for process, connection, job, _ in self._workers:
            try:
                if job is None:
                    connection.send(None)
            except OSError:
                pass
        deadline = time.monotonic() + 5.0
        for process, connection, job, _ in self._workers:
            if job is not None:
                process.kill()  # interrupted mid-sample: its result is lost
            process.join(timeout=max(0.1, deadline - time.monotonic()))
            if process.is_alive():
                process.kill()
                process.join(timeout=1.0)
            connection.close()
        self._workers = []


def _check_reachable(address, timeout=10.0):
    """A TCP connection to a Ray head ``host:port`` (or ``ray://host:port``)
    within ``timeout``: ray.init retries an unreachable address for
    minutes."""
    target = address.split("://", 1)[-1]
    host, _, port = target.rpartition(":")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except (OSError, ValueError) as e:
        raise ConfigError(
            f"--address {address}: cannot reach a Ray head there "
            f"({_one_line(e)}); start one with `ray start --head` or pass "
            "no address to start a local instance"
        ) from e


def _died(seed, exitcode):
    how = (
        f"killed by signal {-exitcode}"
        if exitcode is not None and exitcode < 0
        else f"exit code {exitcode}"
    )
    return {
        "seed": int(seed),
        "status": "error",
        "error": f"WorkerDied: the worker process ended ({how})",
    }


def _timed_out(seed, timeout):
    return {
        "seed": int(seed),
        "status": "error",
        "error": f"Timeout: the sample ran longer than {timeout:g} s wall",
    }


class RayBackend:
    """Ray tasks: joins ``address`` (or $RAY_ADDRESS), else starts a local
    instance with ``workers`` CPUs and stops it at the end. Each task is
    :func:`run_sample` on one CPU; a task whose worker dies is charged to
    its sample (Ray's own retries are off, ours are recorded). A sample's
    timeout counts from its submission, so it includes a fresh Ray
    worker's start-up (seconds: importing pydrake)."""

    name = "ray"

    def __init__(
        self,
        workers,
        address=None,
        task=run_sample,
        timeout=None,
        samples_per_worker=DEFAULT_SAMPLES_PER_WORKER,
    ):
        try:
            import ray
        except ImportError as e:
            raise ConfigError(
                "--backend ray: ray is not installed "
                "(pip install 'closerange[ray]')"
            ) from e
        self._ray = ray
        self._address = address or os.environ.get("RAY_ADDRESS") or None
        self._workers = workers
        self._task = task
        self._timeout = timeout
        self._per_worker = int(samples_per_worker)
        self._started = False

    def describe(self):
        where = self._address or f"a local instance, {self._workers} CPUs"
        return f"Ray ({where})"

    def start(self):
        """Joins or starts the cluster (before any progress is shown)."""
        ray = self._ray
        if ray.is_initialized():
            return
        if self._address and self._address != "auto":
            _check_reachable(self._address)
        kwargs = dict(
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
        if self._address:
            try:
                ray.init(address=self._address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as e:
                raise ConfigError(
                    f"--address {self._address}: cannot join the Ray "
                    f"cluster: {_one_line(e)}"
                ) from e
        else:
            ray.init(num_cpus=self._workers, **kwargs)
            self._started = True

    def run(self, jobs, on_record):
        ray = self._ray
        self.start()
        # max_calls: a Ray worker process is replaced after that many
        # samples, as in the local pool (memory).
        remote = ray.remote(
            num_cpus=1, max_retries=0, max_calls=self._per_worker
        )(_in_worker_env)
        queue = list(jobs)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        # Two tasks per CPU in flight keep the workers busy; with a
        # timeout, one per CPU: the clock starts at submission (Ray does
        # not say when a task starts), so a task must not wait for a CPU.
        window = cpus if self._timeout is not None else 2 * cpus
        running = {}  # ObjectRef -> (seed, started)
        try:
            while queue or running:
                while queue and len(running) < window:
                    seed, args = queue.pop(0)
                    running[remote.remote(self._task, *args)] = (
                        seed,
                        time.monotonic(),
                    )
                done, _ = ray.wait(list(running), num_returns=1, timeout=1.0)
                finished = []
                for ref in done:
                    seed, _ = running.pop(ref)
                    try:
                        record = ray.get(ref)
                    except ray.exceptions.RayError as e:
                        record = {
                            "seed": int(seed),
                            "status": "error",
                            "error": f"RayError: {_one_line(e)}",
                        }
                    finished.append(record)
                if self._timeout is not None:
                    now = time.monotonic()
                    for ref, (seed, started) in list(running.items()):
                        if now - started > self._timeout:
                            ray.cancel(ref, force=True)
                            running.pop(ref)
                            finished.append(_timed_out(seed, self._timeout))
                for record in finished:
                    queue.extend(on_record(record))
        finally:
            for ref in running:
                ray.cancel(ref, force=True)
            self.close()

    def close(self):
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False


# The run -------------------------------------------------------------------


@dataclasses.dataclass
class ValidationResult:
    out_dir: Path
    records: list  # the final record of each requested seed that is done
    ran: int  # attempts run by this call
    interrupted: bool = False
    report: Path | None = None


def run_validation(
    scenario_arg,
    samples,
    out_dir,
    seed=0,
    backend="local",
    address=None,
    workers=None,
    duration=None,
    sample_timeout=None,
    progress=True,
    retries=DEFAULT_RETRIES,
    report=True,
    task=run_sample,
    samples_per_worker=DEFAULT_SAMPLES_PER_WORKER,
):
    """Runs (or resumes) a validation; returns a ValidationResult. See the
    module docstring. ``task`` is the per-sample function (tests swap it
    for one that misbehaves)."""
    module, setup = prepare(scenario_arg, duration)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(
            f"--out {str(out_dir)!r}: cannot create it: {e.strerror or e}"
        ) from e
    _check_run_file(out_dir, setup)
    results = ResultsFile(out_dir / RESULTS_FILE)
    seeds = list(range(int(seed), int(seed) + int(samples)))
    states = sample_states(results.read(), retries)
    attempts = {s: states[s][0] for s in states}
    todo = [s for s in seeds if not (s in states and states[s][1])]
    args_of = {
        s: (setup.diagram, setup.scenario_yaml, s, setup.duration)
        for s in seeds
    }
    workers = int(workers or os.cpu_count() or 1)
    if backend == "ray":
        engine = RayBackend(
            workers, address, task, sample_timeout, samples_per_worker
        )
    elif backend == "local":
        engine = LocalBackend(
            workers, task, sample_timeout, samples_per_worker
        )
    else:
        raise ConfigError(f"--backend {backend!r}: must be local or ray")
    worst_key = getattr(module, "METRICS_WORST", None)
    if todo:
        engine.start()
    bar = _Progress(
        len(seeds), len(seeds) - len(todo), worst_key, progress, engine
    )
    ran = 0

    def on_record(record):
        nonlocal ran
        s = int(record["seed"])
        attempts[s] = attempts.get(s, 0) + 1
        record["attempt"] = attempts[s]
        record["finished_at"] = time.time()
        results.append(record)
        ran += 1
        retry = record["status"] != "ok" and attempts[s] <= retries
        bar.update(record, final=not retry)
        return [(s, args_of[s])] if retry else []

    interrupted = False
    # SIGINT and SIGTERM stop the run cleanly, also when started in the
    # background (where a shell ignores SIGINT for its jobs).
    previous = {
        sig: signal.signal(sig, _interrupt)
        for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        if todo:
            engine.run([(s, args_of[s]) for s in todo], on_record)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    final = final_records(results.read(), seeds, retries)
    result = ValidationResult(out_dir, final, ran, interrupted)
    if report and not interrupted and final:
        from closerange.diagrams.validation_report import write_report

        result.report = write_report(out_dir, setup, final, worst_key)
    return result


def _interrupt(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


class _Progress:
    """tqdm bar: samples done, rate per hour, errors, the running worst."""

    def __init__(self, total, done, worst_key, enabled, engine):
        self._worst_key = worst_key
        self._worst = None
        self._errors = 0
        self._bar = None
        if enabled:
            from tqdm import tqdm

            print(
                f"closerange validate: {total} samples ({done} done) on "
                f"{engine.describe()}",
                file=sys.stderr,
                flush=True,
            )
            self._bar = tqdm(
                total=total,
                initial=done,
                desc="validate",
                unit="sample",
                dynamic_ncols=True,
            )
            self._start = time.monotonic()
            self._ran = 0

    def update(self, record, final):
        if record["status"] != "ok":
            self._errors += 1
        else:
            metrics = record.get("metrics", {})
            key = self._worst_key or next(iter(metrics), None)
            value = metrics.get(key) if key else None
            if value is not None and not math.isnan(value):
                if self._worst is None or value > self._worst[1]:
                    self._worst = (key, value, record["seed"])
        if self._bar is None:
            return
        self._ran += 1 if final else 0
        hours = (time.monotonic() - self._start) / 3600.0
        post = {"per_hour": f"{self._ran / hours:.0f}" if hours else "-"}
        if self._worst:
            key, value, seed = self._worst
            post[f"worst {key}"] = f"{value:.3g} (seed {seed})"
        if self._errors:
            post["errors"] = self._errors
        self._bar.set_postfix(post, refresh=False)
        if final:
            self._bar.update(1)
        else:
            self._bar.refresh()

    def close(self):
        if self._bar is not None:
            self._bar.close()


def main(args):
    """``closerange validate`` (see closerange.diagrams.cli)."""
    result = run_validation(
        args.scenario,
        args.samples,
        args.out,
        seed=args.seed,
        backend=args.backend,
        address=args.address,
        workers=args.workers,
        duration=args.duration,
        sample_timeout=args.sample_timeout,
        progress=not args.quiet,
        samples_per_worker=args.samples_per_worker,
    )
    n_ok = sum(r["status"] == "ok" for r in result.records)
    n_failed = len(result.records) - n_ok
    if result.interrupted:
        print(
            f"closerange validate: interrupted; {len(result.records)} of "
            f"{args.samples} samples are done and kept in "
            f"{result.out_dir / RESULTS_FILE}; the same command resumes.",
            file=sys.stderr,
        )
        return 130
    print(
        f"{n_ok} samples ok, {n_failed} failed; results: "
        f"{result.out_dir / RESULTS_FILE}"
        + (f"; report: {result.report}" if result.report else "")
    )
    return 0
