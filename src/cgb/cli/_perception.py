"""The perception options every command that runs a method shares.

``@with_perception_options`` on a command whose signature ends in
``**perception_params`` adds ``--perception --vlm --base-url --image-detail
--detector --segmenter --noise --vlm-cache`` to it; the command turns what it
receives into a ``PerceptionConfig`` with
``config_from_options(**perception_params)`` (a ``ValueError`` naming the
option when a value is bad). ``--perception`` takes the whole spelling
(``cgb.perception.config``: ``oracle/paper``,
``vlm=openai:MODEL/high,det=oracle/vlm,seg=oracle/vlm``, what results
record); ``--vlm``, ``--detector`` and ``--segmenter`` one part of it each::

    @app.command("demo")
    @with_perception_options
    def demo(bench: Path, **perception_params):
        cfg = config_from_options(**perception_params)
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable
from typing import Any

import typer

if typing.TYPE_CHECKING:
    from cgb.perception.config import PerceptionConfig

#: The shared options' parameter names, in help order (``detail``: the old spelling of ``image_detail``).
PERCEPTION_OPTIONS = ("perception", "vlm", "base_url", "image_detail", "detector", "segmenter", "noise", "vlm_cache",
                      "detail")
DETAILS = ("low", "high")
NOISE_HELP = "none | paper | vlm"
"""The oracle's noise presets as listed in --help (a test keeps it equal to the presets)."""


def _options() -> dict[str, tuple[Any, Any]]:
    """name -> (type, a fresh typer.Option) of the shared options."""
    return {
        "perception": (str | None, typer.Option(
            None, "--perception", help="The whole perception in one string, as results name it: oracle/paper, "
            "openai:MODEL/low, vlm=openai:MODEL,det=gdino (README: Perception spelling).")),
        "vlm": (str | None, typer.Option(
            None, "--vlm", help="Vision-language model: oracle, oracle/NOISE, oracle/NOISE/DETAIL | "
            "openai[:MODEL], openai:MODEL/DETAIL (default oracle; default model gpt-4.1).")),
        "base_url": (str | None, typer.Option(
            None, "--base-url", help="OpenAI-compatible server URL (vLLM, Ollama); default api.openai.com.")),
        "image_detail": (str | None, typer.Option(
            None, "--image-detail", help="Image detail sent to the VLM: low | high (default high).")),
        "detector": (str | None, typer.Option(
            None, "--detector", help="2D detector: oracle | gdino[:PATH] (GroundingDINO, needs the hf extra; "
            "default oracle).")),
        "segmenter": (str | None, typer.Option(
            None, "--segmenter", help="Segmenter: oracle | sam[:PATH] (SAM, needs the hf extra; default oracle).")),
        "noise": (str | None, typer.Option(
            None, "--noise", help=f"Oracle noise preset: {NOISE_HELP} (default vlm with any oracle component).")),
        "vlm_cache": (str | None, typer.Option(
            None, "--vlm-cache", help="VLM response cache file, or 'off' (default: the user cache).")),
        "detail": (str | None, typer.Option(None, "--detail", hidden=True, help="Old spelling of --image-detail.")),
    }


def config_from_options(
    perception: str | None = None,
    vlm: str | None = None,
    base_url: str | None = None,
    image_detail: str | None = None,
    detector: str | None = None,
    segmenter: str | None = None,
    noise: str | None = None,
    vlm_cache: str | None = None,
    detail: str | None = None,
    seed: int = 0,
) -> PerceptionConfig:
    """A validated ``PerceptionConfig``; ``ValueError`` (``PerceptionConfigError``) names the bad option.

    ``detail`` is the old spelling of ``image_detail`` (works for one release, with a warning).
    """
    from cgb.cli._common import deprecated
    from cgb.perception.config import PerceptionConfigError, perception_config

    if detail is not None:
        if image_detail is not None and image_detail != detail:
            raise PerceptionConfigError("--image-detail: given twice (also as its old spelling --detail)")
        deprecated("--detail", "--image-detail")
        image_detail = detail
    try:
        return perception_config(perception, vlm=vlm, detector=detector, segmenter=segmenter, noise=noise,
                                 detail=image_detail, base_url=base_url or None, cache=vlm_cache or None, seed=seed)
    except PerceptionConfigError as exc:
        field, sep, rest = str(exc).partition(": ")
        flag = {"cache": "vlm-cache", "base_url": "base-url", "detail": "image-detail"}.get(field, field)
        if field.startswith("perception"):  # perception 'SPELLING': ...
            raise PerceptionConfigError(f"--{field}: {rest}") from exc
        raise PerceptionConfigError(f"--{flag}: {rest}" if sep else str(exc)) from exc


def with_perception_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """Add the shared perception options to a Typer command taking ``**perception_params``.

    The options are appended to the command's parameters (names must not
    clash with the command's own); their values reach ``func`` through its
    ``**`` parameter, keyed as in ``PERCEPTION_OPTIONS``.
    """
    sig = inspect.signature(func)
    hints = typing.get_type_hints(func)
    own = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    if len(own) == len(sig.parameters):
        raise TypeError(f"{func.__name__}: needs a **perception_params parameter for the perception options")
    clash = {p.name for p in own} & set(PERCEPTION_OPTIONS)
    if clash:
        raise TypeError(f"{func.__name__}: parameters {sorted(clash)} clash with the perception options")
    params = [p.replace(annotation=hints.get(p.name, p.annotation)) for p in own]
    params += [
        inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=typ)
        for name, (typ, opt) in _options().items()
    ]

    def command(*args: Any, **kwargs: Any) -> Any:
        return func(*args, **kwargs)

    command.__signature__ = sig.replace(parameters=params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    if "return" in hints:
        command.__annotations__["return"] = hints["return"]
    for attr in ("__name__", "__qualname__", "__doc__", "__module__"):
        setattr(command, attr, getattr(func, attr))
    return command
