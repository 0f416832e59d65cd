"""The study's web app: the play server's app (``jaxcook.web.create_app``) with the study's pages and API.

    study = load_study("study.toml")                      # checked whole: fails here, never mid-study
    config = ServerConfig(db=..., admin_token=TOKEN, partners=study_partners(study, load_partner),
                          layouts=(study.game.layout,), open_play=False)
    app = create_study_app(study, config)                 # eval/human_study_server.py runs it with uvicorn

Participant routes: ``/`` and ``/study`` (the page), ``GET /api/study`` (texts, questions, labels: what every
participant reads), ``POST /api/study/consent``, ``POST /api/study/decline`` (stores nothing), ``GET
/api/study/state``, ``POST /api/study/{next,practice,game,answers}`` (``Authorization: Bearer <study token>``,
a JSON body naming the stage; see :mod:`jaxcook.study.flow`). Admin routes (the play server's admin cookie or
bearer token): ``/study/admin``, ``GET /api/study/admin/progress``, ``/api/study/admin/games.csv`` (the per-game
table), ``/api/study/admin/participants.csv``, ``/api/study/admin/human_data.pickle`` (the study's games as the
2019 DataFrame); replays through the play server's ``/replay?game=N``. The exports mark each game's
participants' status (``participant_status``; in the pickle ``participant0_status`` / ``participant1_status``);
``?completed_only=1`` leaves out the games of anyone who has not completed the study.

The app is blinded (``create_app(blind=True)``): no route but the admin's names an agent (no menu, no play
page; the websocket's welcome names the partner by its label). The flow is the play server's
:class:`~jaxcook.web.Extension` (``name = "study"``); the handlers below are module-level functions that find it
with ``extension_of(request, "study")``. Everything here comes from ``jaxcook.web``'s public names.
"""

from __future__ import annotations

import csv
import io
import json
import os
import pickle
import tempfile
from pathlib import Path

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route

from jaxcook.study.config import Study
from jaxcook.study.flow import StudyFlow, StudyRequestError
from jaxcook.study.store import counts, game_participant_status, game_rows, participant_table, study_game_ids
from jaxcook.web import (
    STATIC,
    PlayServer,
    ServerConfig,
    bearer_token,
    create_app,
    error_response,
    extension_of,
    is_admin,
    read_body,
    to_2019_frame,
)

MAX_STUDY_BODY = 64 * 1024  # the longest answers page (text answers are capped by the study file)


def _csv(rows: list[dict], filename: str) -> Response:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"content-disposition": f'attachment; filename="{filename}"'})


def _flow(request: Request) -> StudyFlow:
    return extension_of(request, StudyFlow.name)


def _admin(request: Request) -> bool:
    return is_admin(request, _flow(request).server.config.admin_token)


def _refused(e: StudyRequestError) -> JSONResponse:
    return JSONResponse({"error": str(e)} | e.extra, status_code=e.status)


async def _body_of(request: Request):
    """The request's JSON body, or an error response."""
    raw = await read_body(request, MAX_STUDY_BODY)
    if isinstance(raw, Response):
        return raw
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        return error_response(f"the body is not JSON ({e})", 400)


def _export_request(request: Request) -> bool | Response:
    """An admin export's ``completed_only`` (``?completed_only=0|1``), or the refusal: not the admin (403), or
    another value (400)."""
    if not _admin(request):
        return error_response("admin only", 403)
    v = request.query_params.get("completed_only", "0")
    if v not in ("0", "1"):
        return error_response(f"completed_only: 0 or 1, got {v[:20]!r}", 400)
    return v == "1"


async def page(request: Request) -> Response:
    return FileResponse(STATIC / "study.html")


async def root(request: Request) -> Response:
    return RedirectResponse("/study" + (f"?{request.url.query}" if request.url.query else ""), status_code=303)


async def public(request: Request) -> Response:
    return JSONResponse(_flow(request).study.public())


async def _answer(call) -> Response:
    """The flow's answer to a participant's request as JSON, or its refusal (``call``: an awaitable)."""
    try:
        return JSONResponse(await call)
    except StudyRequestError as e:
        return _refused(e)


async def decline(request: Request) -> Response:
    body = await _body_of(request)
    return body if isinstance(body, Response) else await _answer(_flow(request).decline(body))


async def consent(request: Request) -> Response:
    body = await _body_of(request)
    return body if isinstance(body, Response) else await _answer(_flow(request).consent(body))


async def state(request: Request) -> Response:
    return await _answer(_flow(request).state(bearer_token(request)))


async def act(request: Request) -> Response:
    body = await _body_of(request)
    if isinstance(body, Response):
        return body
    return await _answer(_flow(request).act(bearer_token(request), request.path_params["action"], body))


async def admin_page(request: Request) -> Response:
    if not _admin(request):
        return HTMLResponse("<p>Sign in with the admin URL (/admin?token=...) first.</p>", status_code=403)
    return FileResponse(STATIC / "study_admin.html")


async def progress(request: Request) -> Response:
    if not _admin(request):
        return error_response("admin only", 403)
    flow = _flow(request)
    study = flow.study
    rows = await run_in_threadpool(game_rows, flow.server.config.db, study)
    return JSONResponse(flow.progress() | counts(rows, study) | {"agents": list(study.agent_names),
                                                                  "labels": study.labels})


async def games_csv(request: Request) -> Response:
    only = _export_request(request)
    if isinstance(only, Response):
        return only
    flow = _flow(request)
    rows = await run_in_threadpool(game_rows, flow.server.config.db, flow.study, only)
    return _csv(rows, f"{flow.study.name}-games.csv")


async def participants_csv(request: Request) -> Response:
    if not _admin(request):
        return error_response("admin only", 403)
    flow = _flow(request)
    return _csv(await run_in_threadpool(participant_table, flow.server.config.db, flow.study),
                f"{flow.study.name}-participants.csv")


def _trials_pickle(db: Path, study: Study, only: bool) -> bytes:
    """The study's games as the 2019 DataFrame, each seat's participant's study status beside it, pickled."""
    ids = study_game_ids(db, study, completed_only=only)
    if not ids:
        raise ValueError("no finished study games yet" + (" of completed participants" if only else ""))
    status = game_participant_status(db, study, ids)
    df = to_2019_frame(db, ids)
    for seat in (0, 1):  # each seat's participant's study status (None for an agent's seat)
        df[f"participant{seat}_status"] = [
            status[g].get(int(p)) if p == p and p is not None else None
            for g, p in zip(df["game_id"].tolist(), df[f"participant{seat}"].tolist())]
    fd, tmp = tempfile.mkstemp(suffix=".pickle")
    os.close(fd)
    try:
        df.to_pickle(tmp)
        return Path(tmp).read_bytes()
    finally:
        os.unlink(tmp)


async def human_data(request: Request) -> Response:
    only = _export_request(request)
    if isinstance(only, Response):
        return only
    flow = _flow(request)
    try:
        data = await run_in_threadpool(_trials_pickle, flow.server.config.db, flow.study, only)
    except (ValueError, ImportError, pickle.PickleError) as e:
        return error_response(str(e), 404)
    return Response(data, media_type="application/octet-stream",
                    headers={"content-disposition": f'attachment; filename="{flow.study.name}-trials.pickle"'})


#: the study's routes (mounted before the play server's own: ``/`` is the study's)
ROUTES = (
    Route("/", root), Route("/study", page), Route("/study/admin", admin_page),
    Route("/api/study", public), Route("/api/study/consent", consent, methods=["POST"]),
    Route("/api/study/decline", decline, methods=["POST"]),
    Route("/api/study/state", state), Route("/api/study/{action:str}", act, methods=["POST"]),
    Route("/api/study/admin/progress", progress), Route("/api/study/admin/games.csv", games_csv),
    Route("/api/study/admin/participants.csv", participants_csv),
    Route("/api/study/admin/human_data.pickle", human_data),
)


def create_study_app(study: Study, config: ServerConfig | PlayServer, countdown_s: float = 3.0,
                     allowed_hosts=None):
    """The play server's app with ``study``'s flow on it as an extension (``config.open_play`` must be off:
    participants play only what the flow starts)."""
    server = config if isinstance(config, PlayServer) else PlayServer(config)
    if server.config.open_play:
        raise ValueError("a study's server must not let the page start games: set open_play=False")
    flow = StudyFlow(study, server, countdown_s=countdown_s, routes=ROUTES)
    app = create_app(server, allowed_hosts=allowed_hosts, blind=True, extensions=[flow])
    app.state.flow = flow
    return app
