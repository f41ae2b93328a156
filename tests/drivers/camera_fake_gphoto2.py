"""A stand-in for the ``gphoto2`` command-line tool, run as a real subprocess by the tests.

The tests copy this file to ``<tmp>/bin/gphoto2`` behind a ``#!<python>`` line and put that
directory first on PATH. The camera's state lives in the JSON file named by
``$GONIO_FAKE_GPHOTO2_STATE``; every invocation appends its argv to ``state["log"]``.
Output follows gphoto2's ``actions.c`` (``Current:``/``Choice: N VALUE`` lines); options are
processed in command-line order as gphoto2 does.

State keys: ``config`` {name: {current, choices, readonly}}, ``ignore`` (entries whose writes
are accepted and dropped, like a camera that ignores them), ``capture_suffixes`` (files one
capture writes, e.g. ["CR2", "JPG"]), ``counter``, ``hang`` (an action name that sleeps
forever), ``fail`` (an error message printed with exit 1 for any command).
"""

import json
import os
import sys
import time


def main(argv: list[str]) -> int:
    path = os.environ["GONIO_FAKE_GPHOTO2_STATE"]
    with open(path) as f:
        state = json.load(f)
    with open(state["log"], "a") as f:
        f.write(json.dumps(argv) + "\n")
    if state.get("fail"):
        print(f"*** Error: {state['fail']} ***", file=sys.stderr)
        return 1
    filename, force, actions = None, False, []
    args = iter(argv)
    for arg in args:
        if arg == "--port":
            next(args)
        elif arg == "--filename":
            filename = next(args)
        elif arg == "--force-overwrite":
            force = True
        elif arg in ("--get-config", "--set-config-value"):
            actions.append((arg, next(args)))
        elif arg == "--capture-image-and-download":
            actions.append((arg, None))
        else:
            print(f"gphoto2: unknown option {arg}", file=sys.stderr)
            return 2
    for action, value in actions:
        if state.get("hang") == action:
            while True:  # until the driver kills it: no length of sleep is "long enough"
                time.sleep(3600)
        if action == "--get-config":
            entry = state["config"][value]
            print(f"Label: {value}\nReadonly: {int(entry['readonly'])}\nType: RADIO\nCurrent: {entry['current']}")
            for i, choice in enumerate(entry["choices"]):
                print(f"Choice: {i} {choice}")
            print("END")
        elif action == "--set-config-value":
            name, _, new = value.partition("=")
            entry = state["config"][name]
            if entry["readonly"]:
                print(f"*** Error: {name} is read only ***", file=sys.stderr)
                return 1
            if new not in entry["choices"]:
                print(f"*** Error: Choice {new} not found within list of choices. ***", file=sys.stderr)
                return 1
            if name not in state.get("ignore", []):
                entry["current"] = new
        else:
            state["counter"] += 1
            stem = f"IMG_{state['counter']:04d}"
            for suffix in state["capture_suffixes"]:
                out = (filename or "%f.%C").replace("%f", stem).replace("%C", suffix)
                if os.path.exists(out) and not force:
                    print(f"File {out} exists. Overwrite? [y|n] ", end="", flush=True)
                    if not sys.stdin.readline():
                        return 1
                with open(out, "wb") as f:
                    f.write(f"{suffix} data of {stem} at {state['config']['shutterspeed']['current']}".encode())
                print(f"Saving file as {out}")
    with open(path, "w") as f:
        json.dump(state, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
