from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from fluxprobe.contract import ScanCreate, ScanPublic

from ..deps import Analyst, AppStateDep, Hardware

router = APIRouter(tags=["scans"])


@router.post("/scans", response_model=ScanPublic, status_code=201, operation_id="create_scan")
def create_scan(body: ScanCreate, user: Hardware, fp: AppStateDep) -> dict:
    """Queue a 2-D galvo scan (one TDC measurement per pixel); returns its handle."""
    return fp.runs.create("scan", user, body.model_dump())


@router.get("/scans", response_model=list[ScanPublic], operation_id="list_scans")
def list_scans(user: Analyst, fp: AppStateDep) -> list[dict]:
    return fp.runs.list("scan")


@router.get("/scans/{scan_id}", response_model=ScanPublic, operation_id="get_scan")
def get_scan(
    scan_id: str,
    user: Analyst,
    fp: AppStateDep,
    counts: Annotated[
        bool, Query(description="include every done pixel's photon count (O(pixels))")
    ] = False,
) -> dict:
    """A scan's state and progress; its per-pixel counts with ``?counts=true``."""
    return fp.runs.public(fp.runs.row(scan_id, "scan"), counts=counts)


@router.post("/scans/{scan_id}/pause", response_model=ScanPublic, operation_id="pause_scan")
async def pause_scan(scan_id: str, user: Hardware, fp: AppStateDep) -> dict:
    return await fp.runs.control(scan_id, "scan", "pause", user)


@router.post("/scans/{scan_id}/resume", response_model=ScanPublic, operation_id="resume_scan")
async def resume_scan(scan_id: str, user: Hardware, fp: AppStateDep) -> dict:
    """Continue a paused scan, or a failed/interrupted one from its last completed pixel."""
    return await fp.runs.control(scan_id, "scan", "resume", user)


@router.post("/scans/{scan_id}/abort", response_model=ScanPublic, operation_id="abort_scan")
async def abort_scan(scan_id: str, user: Hardware, fp: AppStateDep) -> dict:
    return await fp.runs.control(scan_id, "scan", "abort", user)
