"""``cgb vlm-check``: one question to a chat model, to test a key / server; ``cgb vlm-cache``: cache contents."""

from __future__ import annotations

from pathlib import Path

import typer

from cgb.cli._common import fail, print_json


def register(app: typer.Typer) -> None:
    @app.command("vlm-check")
    def vlm_check(
        model: str = typer.Option("gpt-4.1-2025-04-14", "--model", help="Chat model name."),
        base_url: str | None = typer.Option(None, "--base-url", help="OpenAI-compatible server (default api.openai.com)."),
        api_key_env: str = typer.Option("OPENAI_API_KEY", "--api-key-env", help="Environment variable holding the key."),
        query: str = typer.Option("the lamp on the nightstand closest to the bed", "--query", help="Query to analyse."),
        vlm_cache: str | None = typer.Option(None, "--vlm-cache", help="Cache file, or 'off' (default: user cache)."),
        timeout: float = typer.Option(60.0, "--timeout", help="Seconds per request (in total)."),
        max_retries: int = typer.Option(4, "--max-retries", help="Retries of a failed request (429, 5xx, "
                                        "timeouts, malformed replies)."),
        json_out: bool = typer.Option(False, "--json", help="Print the answer as JSON."),
    ) -> None:
        """Ask one text-only question (query analysis); prints the typed answer, tokens and cost."""
        from dataclasses import asdict

        from cgb.perception.openai_vlm import OpenAIVLM
        from cgb.perception.questions import QueryAnalysis, VLMError

        if timeout <= 0:
            fail(f"--timeout must be > 0 seconds, got {timeout:g}")
        if max_retries < 0:
            fail(f"--max-retries must be >= 0, got {max_retries}")
        cache: str | None = None if vlm_cache == "off" else vlm_cache
        kwargs = {"cache": cache} if vlm_cache is not None else {}
        vlm = OpenAIVLM(model, base_url=base_url, api_key_env=api_key_env, timeout=timeout,
                        max_retries=max_retries, **kwargs)
        try:
            answer = vlm.ask(QueryAnalysis(query=query))
        except VLMError as exc:
            fail(str(exc))
        doc = {"vlm": vlm.name, "base_url": vlm.base_url, **asdict(answer)}
        if json_out:
            print_json(doc)
            return
        u = answer.usage
        typer.echo(f"{vlm.name}: {'valid' if answer.valid else 'INVALID'} answer")
        if answer.valid:
            typer.echo(f"  target {answer.target_class!r}, anchors {answer.anchor_classes}, "
                       f"relation {answer.relation!r}, conditions {answer.conditions}")
        else:
            typer.echo(f"  {answer.error}\n  raw: {answer.raw[:300]!r}")
        if u is not None:
            typer.echo(f"  tokens {u.prompt_tokens} in / {u.completion_tokens} out, ${u.cost_usd:.5f}"
                       f"{' (cached)' if u.cached else ''}")
        if not answer.valid:
            raise typer.Exit(1)

    @app.command("vlm-cache")
    def vlm_cache_cmd(
        path: Path | None = typer.Argument(None, help="Cache file (default: $CGB_CACHE_DIR or ~/.cache/cgb)."),
        json_out: bool = typer.Option(False, "--json", help="Print as JSON."),
    ) -> None:
        """Rows and stored tokens per model in the VLM response cache."""
        from cgb.perception.cache import ResponseCache, default_cache_path

        target = path or default_cache_path()
        if not target.exists():
            fail(f"{target}: no response cache there")
        try:
            st = ResponseCache(target).stats()
        except Exception as exc:  # sqlite3.DatabaseError and friends: not a cache file
            fail(f"{target}: cannot read the response cache ({exc})")
        if json_out:
            print_json(st)
            return
        typer.echo(f"{st['path']}: {st['rows']} cached responses")
        for model, v in st["models"].items():
            typer.echo(f"  {model}: {v['rows']} rows, {v['prompt_tokens']} prompt / {v['completion_tokens']} "
                       "completion tokens")
