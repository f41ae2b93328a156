"""Acquisition: campaigns planned, run and resumed; the ``gonio`` command line on top.

The scripted API (what the CLI is built on)::

    from acquisition import load_campaign, load_rig, make_plan, run_campaign

    campaign = load_campaign("paint.toml")          # or Campaign(...) built in Python
    rig = load_rig("bench.toml")
    plan = make_plan(campaign, rig)                 # symmetry, reachability, order, estimate
    print(plan.summary())
    result = run_campaign(campaign, rig, "out/paint", simulate=True, plan=plan)

``plan_configurations`` plans an arbitrary sequence of configurations; ``open_bench`` and
``Runner`` give full control (see ``examples/scripted_campaign.py``).
"""

from processing.lazy import export_lazily

# Loaded on first use (processing.lazy): ``import acquisition.cli`` stays lean.
export_lazily(__name__, {
    "drivers.rig": "load_rig",
    ".run.bench": "Bench open_bench",
    ".campaign": "Campaign Grid load_campaign parse_campaign",
    ".planner": "Plan make_plan plan_configurations",
    ".run.runner": "RunFault RunInterrupted Runner",
    ".run.folder": "RunResult folder_status",
    ".run.staged": "run_campaign",
    ".products.export": "export_csv",
})
