"""A `command` fitness for `pso` that asks a person: each candidate is described on the terminal and the score
typed there is the fitness (the protocol: docs/fitness-command.md). The candidates arrive on stdin and the answers
leave on stdout, so the questions go to the terminal itself (/dev/tty).

    lfd run experiments/EXPERIMENT.yaml --allow-commands -j 1

(-j 1: one question at a time.) Type a number, or `x` when the motion could not be tried (a failed evaluation).
"""
import json
import sys


def describe(c):
    text = f"iteration {c['iteration']}, particle {c['particle']}: x = [{', '.join(f'{v:.3f}' for v in c['x'])}]"
    t = c.get("trajectory")
    if t:
        text += f"\n  a {t['time_secs'][-1]:.1f} s motion of {len(t['joint_names'])} joints"
    return text


def main():
    with open("/dev/tty", "r+") as tty:
        for line in sys.stdin:
            c = json.loads(line)
            while True:
                tty.write(describe(c) + "\n  score (a number, or x): ")
                tty.flush()
                answer = tty.readline().strip()
                if answer == "x":
                    print(json.dumps({"id": c["id"], "error": "could not be tried"}), flush=True)
                    break
                try:
                    print(json.dumps({"id": c["id"], "fitness": float(answer)}), flush=True)
                    break
                except ValueError:
                    tty.write("  not a number\n")


if __name__ == "__main__":
    main()
