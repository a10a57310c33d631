"""Kill a run at random moments (shared by the batch-job and dataset-job kill tests)."""
import random
import signal
import time


def manifest_lines(folder) -> int:
    """Records in ``folder``'s main manifest so far (0 before it exists)."""
    try:
        return (folder / "manifest.jsonl").read_text().count("\n")
    except FileNotFoundError:
        return 0


def kill_at_random_moments(start, lines, finished, seed: int, *, kills: int = 4) -> int:
    """Start a run (``start()`` returns its Popen) and SIGKILL it after a random
    number (0-3) of new manifest records (``lines()``), somewhere inside the
    next task (render, write, append); again until ``kills`` kills or
    ``finished()``. Returns the number of kills."""
    rng, done = random.Random(seed), 0
    while done < kills and not finished():
        target = lines() + rng.randint(0, 3)  # records before the kill
        proc = start()
        deadline = time.monotonic() + 120
        while lines() < target and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 0.15))
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            done += 1
        proc.communicate()
    return done
