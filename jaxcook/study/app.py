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
page; the websocket's welcome names the partner by its label).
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
from jaxcook.web.app import STATIC, bearer_token, create_app, error_response, is_admin, read_body
from jaxcook.web.export import to_2019_frame
from jaxcook.web.server import PlayServer, ServerConfig

MAX_STUDY_BODY = 64 * 1024  # the longest answers page (text answers are capped by the study file)


def _csv(rows: list[dict], filename: str) -> Response:
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return Response(buf.getvalue(), media_type="text/csv",
                    headers={"content-disposition": f'attachment; filename="{filename}"'})


def study_routes(flow: StudyFlow) -> list[Route]:
    study, server = flow.study, flow.server
    db = server.config.db

    def admin(request: Request) -> bool:
        return is_admin(request, server.config.admin_token)

    def refused(e: StudyRequestError) -> JSONResponse:
        return JSONResponse({"error": str(e)} | e.extra, status_code=e.status)

    async def body_of(request: Request):
        raw = await read_body(request, MAX_STUDY_BODY)
        if isinstance(raw, Response):
            return raw
        try:
            return json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            return error_response(f"the body is not JSON ({e})", 400)

    async def page(request: Request) -> Response:
        return FileResponse(STATIC / "study.html")

    async def root(request: Request) -> Response:
        return RedirectResponse("/study" + (f"?{request.url.query}" if request.url.query else ""), status_code=303)

    async def public(request: Request) -> Response:
        return JSONResponse(study.public())

    async def decline(request: Request) -> Response:
        body = await body_of(request)
        if isinstance(body, Response):
            return body
        try:
            return JSONResponse(await flow.decline(body))
        except StudyRequestError as e:
            return refused(e)

    def completed_only(request: Request) -> bool | Response:
        v = request.query_params.get("completed_only", "0")
        if v not in ("0", "1"):
            return error_response(f"completed_only: 0 or 1, got {v[:20]!r}", 400)
        return v == "1"

    async def consent(request: Request) -> Response:
        body = await body_of(request)
        if isinstance(body, Response):
            return body
        try:
            return JSONResponse(await flow.consent(body))
        except StudyRequestError as e:
            return refused(e)

    async def state(request: Request) -> Response:
        try:
            return JSONResponse(await flow.state(bearer_token(request)))
        except StudyRequestError as e:
            return refused(e)

    async def act(request: Request) -> Response:
        body = await body_of(request)
        if isinstance(body, Response):
            return body
        try:
            return JSONResponse(await flow.act(bearer_token(request), request.path_params["action"], body))
        except StudyRequestError as e:
            return refused(e)

    async def admin_page(request: Request) -> Response:
        if not admin(request):
            return HTMLResponse("<p>Sign in with the admin URL (/admin?token=...) first.</p>", status_code=403)
        return FileResponse(STATIC / "study_admin.html")

    async def progress(request: Request) -> Response:
        if not admin(request):
            return error_response("admin only", 403)
        rows = await run_in_threadpool(game_rows, db, study)
        return JSONResponse(flow.progress() | counts(rows, study) | {"agents": list(study.agent_names),
                                                                      "labels": study.labels})

    async def games_csv(request: Request) -> Response:
        if not admin(request):
            return error_response("admin only", 403)
        only = completed_only(request)
        if isinstance(only, Response):
            return only
        return _csv(await run_in_threadpool(game_rows, db, study, only), f"{study.name}-games.csv")

    async def participants_csv(request: Request) -> Response:
        if not admin(request):
            return error_response("admin only", 403)
        return _csv(await run_in_threadpool(participant_table, db, study), f"{study.name}-participants.csv")

    async def human_data(request: Request) -> Response:
        if not admin(request):
            return error_response("admin only", 403)
        only = completed_only(request)
        if isinstance(only, Response):
            return only

        def frame() -> bytes:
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

        try:
            data = await run_in_threadpool(frame)
        except (ValueError, ImportError, pickle.PickleError) as e:
            return error_response(str(e), 404)
        return Response(data, media_type="application/octet-stream",
                        headers={"content-disposition": f'attachment; filename="{study.name}-trials.pickle"'})

    return [
        Route("/", root), Route("/study", page), Route("/study/admin", admin_page),
        Route("/api/study", public), Route("/api/study/consent", consent, methods=["POST"]),
        Route("/api/study/decline", decline, methods=["POST"]),
        Route("/api/study/state", state), Route("/api/study/{action:str}", act, methods=["POST"]),
        Route("/api/study/admin/progress", progress), Route("/api/study/admin/games.csv", games_csv),
        Route("/api/study/admin/participants.csv", participants_csv),
        Route("/api/study/admin/human_data.pickle", human_data),
    ]


def create_study_app(study: Study, config: ServerConfig | PlayServer, countdown_s: float = 3.0,
                     allowed_hosts=None):
    """The play server's app with ``study``'s flow on it (``config.open_play`` must be off: participants play
    only what the flow starts)."""
    server = config if isinstance(config, PlayServer) else PlayServer(config)
    if server.config.open_play:
        raise ValueError("a study's server must not let the page start games: set open_play=False")
    flow = StudyFlow(study, server, countdown_s=countdown_s)
    app = create_app(server, routes=study_routes(flow), allowed_hosts=allowed_hosts, blind=True)
    app.state.flow = flow
    return app
