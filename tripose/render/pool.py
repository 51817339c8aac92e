"""Rendering patches in several worker processes, each with its own OpenGL context.

Worker processes are *spawned*, not forked: an OpenGL context (EGL or OSMesa) does not survive
a fork, and a forked child would share the parent's. Each worker gets the meshes once (at
start-up), opens one :class:`tripose.render.renderer.Renderer`, and renders chunks of views that
the parent hands out; the parent puts the chunks back in order, so the output is the one a
single process gives, byte for byte (same renderer, same views, same arithmetic).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

import numpy as np
import trimesh
from tqdm.auto import tqdm

#: Views per task: large enough to amortise the hand-off, small enough to balance the workers.
CHUNK = 48
#: Smallest set worth a pool. Each spawned worker imports torch, pyrender and the entry point
#: and opens its own GL context: about 20 s on a 2-core VM, where a 240-view set took 24 s in
#: two workers and 5 s in one process. Smaller sets render in the calling process.
POOL_MIN_VIEWS = 2000


def pool_pays(views: int, workers: int) -> bool:
    """Whether ``workers`` (``render_workers``) processes should render a set of ``views``:
    more than one asked for, and the set large enough to repay their start-up."""
    return workers > 1 and views >= POOL_MIN_VIEWS


_worker: dict = {}


@contextmanager
def _spawn_without_main() -> Iterator[None]:
    """While open, spawned children leave the parent's ``__main__`` alone.

    A spawned child first re-imports the parent's main module (``tripose.train`` with Lightning,
    Hydra and the whole pipeline, under ``python -m tripose.train``), then the modules its tasks
    need. The workers' tasks and initialisers are functions of tripose's own modules, so the
    main module is dead weight: about 4 s of each pool's start-up here (a two-worker pool took
    10.3-10.5 s under the entry point's imports, 5.7-6.8 s without). multiprocessing skips it
    when ``__main__`` has neither a module spec nor a file, as in an interactive session; both
    are hidden while the workers start and put back at once.
    """
    main = sys.modules["__main__"]
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if k in main.__dict__}
    main.__spec__ = None
    main.__dict__.pop("__file__", None)
    try:
        yield
    finally:
        main.__dict__.pop("__spec__", None)
        main.__dict__.update(saved)


def _share_cores(workers: int) -> None:
    """Gives this worker's Mesa llvmpipe its share of the cores (``LP_NUM_THREADS``, read when
    the GL context opens), unless the user set it: by default every context starts one
    rasteriser thread per core, and ``workers`` contexts on as many cores then fight for them
    (on a 2-core VM the LM-O templates took 73 s in two workers with 2 threads each, 62 s with 1)."""
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))
    # Ctrl-C reaches every process of the terminal's group: the parent ends the pool and says
    # "interrupted" in one line; a worker's own KeyboardInterrupt would print a traceback each.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _init(meshes: Sequence[trimesh.Trimesh], side: int, workers: int) -> None:
    _share_cores(workers)
    from tripose.render.renderer import Renderer

    _worker.update(meshes=meshes, renderer=Renderer(side, side), current=None)


def _run(task: tuple[int, np.ndarray, np.ndarray, Callable, np.ndarray | None]) -> dict[str, np.ndarray]:
    o, Rs, ds, render_views, lights = task
    if _worker["current"] != o:
        _worker["renderer"].set_mesh(_worker["meshes"][o])
        _worker["current"] = o
    return render_views(_worker["renderer"], Rs, ds, lights=lights)


def render_in_workers(
    meshes: Sequence[trimesh.Trimesh],
    rotations: Sequence[np.ndarray],
    distances: Sequence[np.ndarray],
    side: int,
    render_views: Callable[[object, np.ndarray, np.ndarray], dict[str, np.ndarray]],
    workers: int,
    desc: str = "render",
    lights: Sequence[np.ndarray] | None = None,
) -> Iterator[dict[str, np.ndarray]]:
    """Renders every object's views in ``workers`` spawned processes, yielding the chunks as
    they come, in order (object by object, each object's views in order).

    A generator, so that the caller can copy each chunk into place and drop it: the set is then
    held once, not once in chunks and again joined. The pool lives while it is iterated.

    Args:
        meshes: the objects.
        rotations, distances: per object, (N_o, 3, 3) rotations and (N_o,) distances.
        side: renderer side in pixels.
        render_views: ``(renderer, Rs, ds, lights=...) -> arrays``, a function of an importable
            module (it is pickled by name, and the workers do not import the parent's
            ``__main__``), run in the workers with the object's mesh set.
        workers: processes (>= 2; one process needs no pool).
        lights: per object, optional (N_o, 7) sampled lights, chunked like the views.

    Yields:
        Each chunk's arrays (at most ``CHUNK`` views of one object).
    """
    if workers < 2:  # checked at the call, not at the first chunk
        raise ValueError(f"render_in_workers needs >= 2 workers, got {workers}")
    return _chunks_in_workers(meshes, rotations, distances, side, render_views, workers, desc, lights)


def _chunks_in_workers(meshes, rotations, distances, side, render_views, workers, desc, lights) -> Iterator[dict[str, np.ndarray]]:
    """The generator behind :func:`render_in_workers` (same arguments, already checked)."""
    tasks = [
        (o, Rs[i: i + CHUNK], ds[i: i + CHUNK], render_views, None if lights is None else lights[o][i: i + CHUNK])
        for o, (Rs, ds) in enumerate(zip(rotations, distances)) for i in range(0, len(Rs), CHUNK)
    ]
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init,
                             initargs=(list(meshes), side, workers)) as pool:
        # map keeps the task order, and an object's chunks are contiguous in it.
        with _spawn_without_main():  # the workers start at the first submission
            results = pool.map(_run, tasks)
        # One bar over every view of every object.
        total = sum(len(t[1]) for t in tasks)
        with tqdm(total=total, desc=f"render {desc} ({workers} workers)", unit="view", leave=False) as bar:
            for (o, Rs, *_), arrays in zip(tasks, results):
                bar.set_description(f"render {desc} ({workers} workers): object {o + 1} of {len(meshes)}")
                bar.update(len(Rs))
                yield arrays


def _init_scenes(bank: Sequence[trimesh.Trimesh], textures: Sequence[np.ndarray], shadows: bool, side: int,
                 workers: int) -> None:
    _share_cores(workers)
    from tripose.render.scene import SceneRenderer

    _worker.update(scene_renderer=SceneRenderer(side, bank, textures, shadows))


def _run_scene(task: tuple[Callable, tuple]) -> dict[str, np.ndarray]:
    fn, args = task
    return fn(_worker["scene_renderer"], *args)


def scenes_in_workers(
    bank: Sequence[trimesh.Trimesh], textures: Sequence[np.ndarray], shadows: bool, side: int,
    render: Callable[..., dict[str, np.ndarray]], tasks: Sequence[tuple], workers: int,
) -> list[dict[str, np.ndarray]]:
    """``render(scene_renderer, *task)`` for every task, in ``workers`` spawned processes that each
    open one :class:`tripose.render.scene.SceneRenderer` of the bank and textures; results in task
    order (one task per object: each draws its layouts from its own generator). ``render``, like
    :func:`render_in_workers`' function, must come from an importable module, not ``__main__``."""
    if workers < 2:
        raise ValueError(f"scenes_in_workers needs >= 2 workers, got {workers}")
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_scenes,
                             initargs=(list(bank), list(textures), shadows, side, workers)) as pool:
        with _spawn_without_main():
            results = pool.map(_run_scene, [(render, t) for t in tasks])
        return list(tqdm(results, total=len(tasks), desc=f"render scenes ({workers} workers)", unit="object",
                         leave=False))
