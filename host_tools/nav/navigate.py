"""One pass over an IMU stream with one or more models (the stream is read once).

:func:`navigate` applies the gap rule (``inputs.contiguous_chunks``), builds each model
at the first sample and feeds every gap-free chunk to all of them in turn, so memory
stays one chunk however long the run, and the models' results share the same output
samples (the summary compares them sample by sample).
"""

from __future__ import annotations

from tqdm import tqdm

from host_tools.exceptions import UsageError
from host_tools.nav import MODELS, NavErrors
from host_tools.nav.inputs import DEFAULT_MAX_GAP_SAMPLES, contiguous_chunks, output_every_samples, sample_time_s
from host_tools.nav.linear import linear_model
from host_tools.nav.simplified import simplified_model
from host_tools.nav.strapdown import Strapdown, from_first_truth_row

#: A progress bar is shown (on a terminal) above this many samples.
PROGRESS_MIN_SAMPLES = 2_000_000


def navigate(chunks, rate_hz: float, models, *, truth=None, errors=None, output_interval_s: float = 1.0,
             max_gap_samples: int = DEFAULT_MAX_GAP_SAMPLES, gap_reasons=None,
             total_samples: int | None = None, progress: bool | None = None,
             alignment=None) -> list[NavErrors]:
    """Navigate ``chunks`` (an iterable of ``inputs.ImuChunk``) with each of ``models``.

    ``truth`` (``strapdown.Truth``) is needed by the strapdown model, ``errors``
    (``error_config.ErrorConfig``) by the simplified and linear ones. ``alignment``
    (``align.Alignment``): the strapdown model starts from its attitude, and ``chunks``
    must start with the alignment's last sample; None is perfect alignment. ``progress``: a
    tqdm bar; None shows it only on a terminal for runs above PROGRESS_MIN_SAMPLES.
    Returns one NavErrors per model, in the order given, with the gap reports.
    """
    unknown = [m for m in models if m not in MODELS]
    if unknown:
        raise UsageError(f"unknown model {unknown[0]!r}: choose from {', '.join(MODELS)}")
    if "strapdown" in models and truth is None:
        raise UsageError("the strapdown model needs the truth")
    if any(m != "strapdown" for m in models) and errors is None:
        raise UsageError("the simplified and linear models need the sensor errors (--errors)")
    if truth is not None and alignment is None:
        chunks = from_first_truth_row(chunks, rate_hz, truth)
    first, filled, gaps = contiguous_chunks(chunks, rate_hz, max_gap_samples, gap_reasons)
    every = output_every_samples(rate_hz, output_interval_s)
    build = {"strapdown": lambda: Strapdown(first, rate_hz, every, truth, alignment),
             "linear": lambda: linear_model(first, rate_hz, every, errors),
             "simplified": lambda: simplified_model(first, rate_hz, every, errors)}
    runners = [build[m]() for m in models]
    parts: list[list[tuple]] = [[] for _ in runners]
    if progress is None:
        disable = None if (total_samples or 0) > PROGRESS_MIN_SAMPLES else True   # None: tty only
    else:
        disable = not progress
    with tqdm(total=total_samples, unit="sample", unit_scale=True, disable=disable,
              desc="navigating", leave=False) as bar:
        for chunk in filled:
            for runner, out in zip(runners, parts):
                out.append(runner.step(chunk))
            bar.update(int(chunk.real.sum()))
    start_s = float(sample_time_s(first.sample_counter[0], rate_hz))
    return [NavErrors.concatenate(r.model, out, list(r.notes), gaps, start_s) for r, out in zip(runners, parts)]


def run_strapdown(chunks, rate_hz: float, truth, **kwargs) -> NavErrors:
    """The strapdown model alone on an iterable of ImuChunk (see :func:`navigate`)."""
    return navigate(chunks, rate_hz, ["strapdown"], truth=truth, **kwargs)[0]


def run_linear(chunks, rate_hz: float, errors, **kwargs) -> NavErrors:
    """The linear model alone on an iterable of ImuChunk (see :func:`navigate`)."""
    return navigate(chunks, rate_hz, ["linear"], errors=errors, **kwargs)[0]


def run_simplified(chunks, rate_hz: float, errors, **kwargs) -> NavErrors:
    """The simplified model alone on an iterable of ImuChunk (see :func:`navigate`)."""
    return navigate(chunks, rate_hz, ["simplified"], errors=errors, **kwargs)[0]
