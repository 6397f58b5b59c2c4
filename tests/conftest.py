from __future__ import annotations

from pnpcam.console import blas_one_thread

# as the `pnpcam` command does: numpy's BLAS with one thread, so this process stays
# single-threaded and pnpcam.parallel runs its halves on two cores here too
blas_one_thread()

from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pnpcam.plan.scene import Scene, SceneOptions, make_scene
from pnpcam.resources import sample_path
from pnpcam.voxel.grid import VoxelGrid
from pnpcam.voxel.io import RasterSpec, load_structure

# The paper's worked example (Figs. 2-7): (x, z) of source 1..8 and destination 1'..8'.
WORKED_SOURCE = [(-1, 0), (0, 0), (1, 0), (2, 0), (3, 0), (0, 1), (1, 1), (2, 1)]
WORKED_DEST = [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2), (0, 3), (1, 3)]


def grid_from_xz(cells: list[tuple[int, int]], name: str, pitch: float = 10.0) -> VoxelGrid:
    x0 = min(c[0] for c in cells)
    occ = np.zeros((max(c[0] for c in cells) - x0 + 1, 1, max(c[1] for c in cells) + 1), bool)
    for x, z in cells:
        occ[x - x0, 0, z] = True
    return VoxelGrid(occ, pitch, name, (x0, 0))


@pytest.fixture
def worked_scene() -> Scene:
    return make_scene(grid_from_xz(WORKED_SOURCE, "s"), grid_from_xz(WORKED_DEST, "d"), SceneOptions(align=False))


@pytest.fixture
def job_files(tmp_path: Path) -> tuple[Path, Any]:
    """The tiny test job on ``grbl-gantry`` written as ``job.gcode`` and ``job.plan.json`` in
    ``tmp_path``: ``(program path, job)`` (the streamer's CLI tests)."""
    import json

    from jobs import tiny_job

    from pnpcam.plan.planner import plan_to_dict

    job = tiny_job("grbl-gantry")
    prog = tmp_path / "job.gcode"
    prog.write_text(job.program.text)
    (tmp_path / "job.plan.json").write_text(json.dumps(plan_to_dict(job.plan)))
    return prog, job


@cache
def sample_grid(name: str) -> VoxelGrid:
    p = sample_path(name)
    assert p is not None
    return load_structure(p, RasterSpec(pitch_mm=10.0))


def tiny_pair() -> tuple[VoxelGrid, VoxelGrid]:
    """A 12-part job: an L-shaped pile becomes a tower and a step (with stock)."""
    src = np.zeros((3, 2, 2), bool)
    src[:, :, 0] = True
    src[0, 0, 1] = True
    dst = np.zeros((2, 2, 3), bool)
    dst[0, 0, :] = True
    dst[1, 0, :2] = True
    dst[:, 1, 0] = True
    return VoxelGrid(src, 10.0, "tiny-src"), VoxelGrid(dst, 10.0, "tiny-dst")


#: the tests marked ``slow`` (each over ~0.75 s on two cores at low load, most over 1.5 s: whole sample jobs through the CLI,
#: Hypothesis over built programs, headless Chromium, the streamer's fault matrix), by file and
#: function (every parameter): ``python -m pytest -m "not slow"`` leaves them out for the
#: edit-test loop; CI runs everything.  Kept here, in one table, so that files being rewritten
#: elsewhere need no edit; tests/test_house.py checks that every name still names a test.
SLOW: dict[str, tuple[str, ...]] = {
    "test_build.py": (
        "test_adaptive_clearance_is_faster_and_verified",
        "test_build_cli_writes_program_and_plan",
        "test_build_leaves_nothing_when_verification_fails",
        "test_job_too_big_for_envelope",
        "test_more_samples_verify",
        "test_verify_rebuilds_worlds_from_meshes",
        "test_verify_takes_the_machine_from_the_program_header",
    ),
    "test_cli_plan.py": (
        "test_compare_by_time_prints_the_machine_time_build_gives",
        "test_compare_prints_every_strategy_against_the_bound",
    ),
    "test_firmware_linuxcnc.py": (
        "test_rs274_replays_sample_jobs_move_for_move",
        "test_rs274_runs_the_vacuum_sensor_checks",
    ),
    "test_inputs_corpus.py": (
        "test_plan_file_hygiene",
    ),
    "test_jobchoice.py": (
        "test_build_records_the_choice_and_align_overlap_keeps_the_paper",
        "test_choice_is_never_worse_than_the_paper_and_turns_never_slower",
    ),
    "test_kernels_nojit.py": (
        "test_no_jit_plans_the_compiled_kernels_moves",
    ),
    "test_objective.py": (
        "test_stages_by_time_are_los_stages",
        "test_time_objective_is_never_slower_than_the_strategy",
        "test_time_pairing_never_breaks_top_access_or_support",
    ),
    "test_outputs.py": (
        "test_a_failing_build_leaves_the_previous_job",
        "test_build_on_a_full_disk_leaves_the_old_job",
        "test_build_to_a_device_writes_nothing_beside_it",
        "test_build_to_stdout",
        "test_build_when_a_rename_fails_puts_the_others_back",
        "test_build_when_a_temporary_cannot_be_written",
        "test_preview_and_report_follow_the_same_rules",
    ),
    "test_parallel.py": (
        "test_fastest_on_two_cores_is_fastest_on_one",
        "test_the_command_writes_the_same_program_on_one_and_two_cores",
        "test_the_walk_split_in_two_ranges_gives_the_walk_in_one",
        "test_two_cores_choose_and_build_what_one_does",
    ),
    "test_plan_guard.py": (
        "test_an_admitted_job_runs_within_its_estimate",
        "test_gos_estimate_is_tight_where_its_matrix_dominates",
    ),
    "test_report.py": (
        "test_compare_labels_compute_time_and_estimates_machine_time",
        "test_report_and_build_report_cli",
        "test_report_in_headless_chromium",
    ),
    "test_report_setup.py": (
        "test_page_lists_inputs_stock_in_mm_settings_and_lines",
        "test_setup_sheet_and_line_links_in_headless_chromium",
        "test_setup_sheet_puts_each_stock_part_at_its_cell_in_mm",
    ),
    "test_stream.py": (
        "test_grbl_char_count_streams_everything_without_overflow",
        "test_grbl_eeprom_write_loses_lines_when_streamed_in_a_burst",
        "test_grbl_error_anywhere_names_its_line",
        "test_grbl_that_resets_on_open_gets_every_line_once",
        "test_marlin_that_resets_on_open_gets_every_line_once",
        "test_progress_counts_whole_moves",
        "test_resume_from_a_move",
        "test_silent_controller_times_out",
        "test_stream_cli",
    ),
    "test_stream_faults.py": (
        "test_a_second_ctrl_c_holds_then_empties_the_controller",
        "test_line_noise_stops_in_time_with_or_without_the_buffer_field",
        "test_the_stop_after_a_silence_has_one_deadline",
    ),
    "test_stream_operator.py": (
        "test_each_kind_on_each_firmware",
        "test_the_stop_names_the_signal_that_stopped_it",
    ),
    "test_stream_recovery.py": (
        "test_a_crash_of_pnpcam_leaves_a_journal_the_resume_finishes_from",
        "test_any_stop_then_the_printed_command_places_every_part_once",
        "test_ctrl_c_stops_safely",
        "test_error_while_carrying_sets_the_part_down_and_resume_finishes",
        "test_marlin_resend_of_an_acknowledged_line_is_refused",
        "test_rejected_settle_dwell_makes_the_grip_uncertain",
    ),
    "test_stream_sense.py": (
        "test_a_part_lost_in_the_carry_stops_at_once_and_is_never_placed",
    ),
    "test_verify_batch.py": (
        "test_margin_check_matches_brute_force",
    ),
    "test_verify_world.py": (
        "test_batches_of_the_overlapped_toolpath_give_the_same_travels",
        "test_overlap_travels_at_once_are_the_per_travel_candidates",
    ),
    "test_wheel.py": (
        "test_wheel_contains_data_and_installed_layout_finds_it",
    ),
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of :data:`SLOW` ``slow``."""
    for item in items:
        name = getattr(item, "originalname", item.name)
        if name in SLOW.get(item.path.name, ()):
            item.add_marker(pytest.mark.slow)
