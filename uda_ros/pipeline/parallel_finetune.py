"""Fine-tuning the strategies of one round side by side, one process per strategy.

At batch 4, a DeepLabV3 on the CPU uses a second thread poorly, so a round trains its strategies in
worker processes that split the cores between them (measured in bench/bench_finetune.py and
docs/ADAPTATION.md). A strategy's run is the one it would be in-process (same seeds, data order,
steps); only the floating-point summation order follows the thread count.
"""

from __future__ import annotations

import copy
import multiprocessing as mp
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from uda_ros.pipeline.config import TRAINING_LABELS, AdaptConfig, epochs_for
from uda_ros.pipeline.stages import FinetuneData, finetune

#: State of one worker process, set once by _init_worker (the images are large; tasks stay small).
_WORKER: dict = {}


def auto_workers(n_strategies: int, device: str) -> int:
    """One process per strategy up to one per core on the CPU; a GPU is shared better by one process."""
    if device != "cpu":
        return 1
    return max(1, min(n_strategies, os.cpu_count() or 1))


def images_trained(n_images: int, strategy: str, cfg: AdaptConfig) -> int:
    """Images one strategy's fine-tuning on n_images frames steps through (DataLoader with drop_last)."""
    n = n_images * len(TRAINING_LABELS[strategy])
    batch = min(cfg.batch_size, n)
    return (n // batch) * batch * epochs_for(strategy, cfg.epochs)


def _train_path(checkpoint_dir: Path | None, strategy: str) -> Path | None:
    """Where a strategy's interrupted fine-tuning is resumed from (None: no resuming)."""
    return None if checkpoint_dir is None else Path(checkpoint_dir) / f"{strategy}.train.pt"


@dataclass(frozen=True)
class Hooks:
    """How a round's fine-tuning reports as it goes."""

    log: Callable[[str], None] = tqdm.write
    #: on_batch(strategy, images) after every optimiser step of a strategy.
    on_batch: Callable[[str, int], None] | None = None
    #: tqdm bars (off in nodes, which log instead).
    progress: bool = True


def _init_worker(models, data: FinetuneData, cfg, threads, done, stop, messages, checkpoint_dir) -> None:
    import torch

    torch.set_num_threads(threads)
    _WORKER.update(models=models, data=data, cfg=cfg, done=done, stop=stop, messages=messages,
                   checkpoint_dir=checkpoint_dir)


def _train_in_worker(strategy: str) -> dict:
    w = _WORKER
    done = w["done"][strategy]

    def on_batch(n: int) -> None:
        with done.get_lock():
            done.value += n
        if w["stop"].value:
            raise RuntimeError(f"{strategy}: stopped, another strategy failed")

    model = finetune(copy.deepcopy(w["models"][strategy]), w["data"], strategy, w["cfg"], progress=False,
                     checkpoint_path=_train_path(w["checkpoint_dir"], strategy),
                     log=lambda msg: w["messages"].put(f"{strategy}: {msg}"), on_batch=on_batch)
    return {k: v.cpu() for k, v in model.state_dict().items()}


def finetune_strategies(source_model, data: FinetuneData, strategies: Sequence[str], cfg: AdaptConfig, *,
                        workers: int = 0, hooks: Hooks = Hooks(), checkpoint_dir: Path | None = None,
                        start_models: Mapping[str, object] | None = None) -> dict:
    """{strategy: fine-tuned copy of source_model, in eval mode} for every strategy but pt.

    start_models: {strategy: model} fine-tuned instead of source_model for those strategies (the
    graph's continual rounds carry each strategy's model on).
    workers: processes to train in (0 = auto_workers); 1 trains one strategy after the other here.
    With checkpoint_dir, each strategy's training state is kept in CHECKPOINT_DIR/<strategy>.train.pt
    after every epoch, and an interrupted fine-tuning resumes from it.
    """
    log, on_batch = hooks.log, hooks.on_batch
    todo = [s for s in strategies if s != "pt"]
    if not todo:
        return {}
    start = {s: (start_models or {}).get(s, source_model) for s in todo}
    workers = min(workers or auto_workers(len(todo), cfg.device), len(todo))
    if workers <= 1:
        return {s: finetune(copy.deepcopy(start[s]), data, s, cfg, log=log, progress=hooks.progress,
                            checkpoint_path=_train_path(checkpoint_dir, s),
                            on_batch=None if on_batch is None else lambda n, s=s: on_batch(s, n))
                for s in todo}

    ctx = mp.get_context("spawn")  # fork would copy a process that already runs torch's thread pools
    done, stop, messages = {s: ctx.Value("q", 0) for s in todo}, ctx.Value("b", 0), ctx.SimpleQueue()
    threads = max(1, (os.cpu_count() or 1) // workers)
    needed = {name for s in todo for name in TRAINING_LABELS[s]}
    needed_data = replace(data, label_sets={k: v for k, v in data.label_sets.items() if k in needed},
                          rehearsal=list(data.rehearsal))
    init = (start, needed_data, cfg, threads, done, stop, messages, checkpoint_dir)
    total = sum(images_trained(len(data.images) + len(data.rehearsal), s, cfg) for s in todo)
    log(f"fine-tuning {', '.join(todo)} in {workers} processes of {threads} thread(s)")
    models = {}
    seen = dict.fromkeys(todo, 0)
    bar = tqdm(total=total, desc=f"train x{workers}", unit="img", disable=not hooks.progress)
    try:
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker, initargs=init) as pool:
            pending = {pool.submit(_train_in_worker, s): s for s in todo}
            try:
                while pending:
                    finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
                    while not messages.empty():
                        log(messages.get())
                    for s, value in done.items():
                        if value.value > seen[s]:
                            bar.update(value.value - seen[s])
                            if on_batch is not None:
                                on_batch(s, value.value - seen[s])
                            seen[s] = value.value
                    for future in finished:
                        strategy = pending.pop(future)
                        model = copy.deepcopy(start[strategy])
                        model.load_state_dict(future.result())
                        models[strategy] = model.eval()
            except BaseException:
                # The run is lost: the other strategies stop at their next batch instead of the pool's
                # exit waiting minutes for them, and those not started are dropped.
                stop.value = 1
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    finally:
        bar.close()
    return {s: models[s] for s in todo}
