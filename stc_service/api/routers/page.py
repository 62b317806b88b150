"""GET /: the live status page (server-rendered HTML; the JS follows /events)."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from stc_service.api.state import StateDep
from stc_service.capture.rig_holder import simulated_actions
from stc_service.skeleton.joints import JOINT_NAMES, PARENTS

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parents[1] / "templates"))

router = APIRouter(include_in_schema=False)


@router.get("/", response_class=HTMLResponse)
def status_page(request: Request, state: StateDep) -> HTMLResponse:
    holder = state.rig
    actions = list(simulated_actions() or []) if holder.simulated else []
    current = holder.current_action()
    if current and current not in actions and holder.simulated:
        actions.insert(0, current)
    return TEMPLATES.TemplateResponse(
        request,
        "index.html",
        {
            "rig_name": holder.config.name,
            "camera_ids": list(holder.config.camera_ids),
            "simulated": holder.simulated,
            "actions": actions,
            "default_action": current or "arm-stretch",
            "fps": holder.config.trigger.fps,
            "token_required": state.settings.api_token is not None,
            "joint_names": list(JOINT_NAMES),
            "parents": PARENTS.tolist(),
        },
    )
