"""Environment slots in one child process, stepped asynchronously.

Gymnasium's ``AsyncVectorEnv`` runs one process per environment copy; the pipelined evaluator
wants the opposite: many copies stepped one after another in a single worker, so that the main
process computes the model's next actions for one group of episodes while the worker steps the
other group's environments. ``EnvSlotsWorker`` wraps ``EnvSlots`` (``seqrl.envs.slots``: each slot
plays one episode at a time, only live slots step) living in a child process; results come back
through a pipe.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import CloudpickleWrapper

from seqrl.envs.slots import EnvSlots

_ERROR = "__worker_error__"


def _serve(connection, factory: CloudpickleWrapper, num_envs: int) -> None:
    envs = None
    try:
        envs = EnvSlots(factory.fn, num_envs)
        while True:
            command, payload = connection.recv()
            if command == "start":
                connection.send(envs.start(*payload))
            elif command == "step":
                connection.send(envs.step(*payload))
            elif command == "spaces":
                connection.send((envs.single_observation_space, envs.single_action_space))
            elif command == "close":
                break
    except (EOFError, KeyboardInterrupt):
        pass
    except Exception as exc:  # the parent re-raises it, with the worker's message
        connection.send((_ERROR, f"{type(exc).__name__}: {exc}"))
    finally:
        if envs is not None:
            envs.close()
        connection.close()


class EnvSlotsWorker:
    """``num_envs`` slots of ``factory()`` in one child process: ``start``, then ``step_async`` /
    ``step_wait`` pairs; the same return values as ``EnvSlots``."""

    def __init__(self, factory: Callable[[], gym.Env], num_envs: int):
        self.num_envs = num_envs
        # spawned, not forked: the parent runs torch's threads, and a fork copies their locks in whatever
        # state they are (a child that then takes one waits forever). It costs the child's imports once per
        # evaluation (a 10-slot Hopper worker started in 0.55 s against a fork's 0.26, on a loaded 2-core
        # AMD EPYC Zen 5), and a script that evaluates with pipelined workers needs the
        # `if __name__ == "__main__":` guard that spawned processes need.
        context = mp.get_context("spawn")
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, CloudpickleWrapper(factory), num_envs), daemon=True)
        self._process.start()
        child.close()
        self._connection.send(("spaces", None))
        self.single_observation_space, self.single_action_space = self._receive()
        self._waiting = False

    def _receive(self):
        try:
            message = self._connection.recv()
        except EOFError:
            self._process.join(timeout=5)
            raise RuntimeError(f"the environment worker (pid {self._process.pid}) exited; exit code {self._process.exitcode}") from None
        if isinstance(message, tuple) and len(message) == 2 and isinstance(message[0], str) and message[0] == _ERROR:
            self._waiting = False
            raise RuntimeError(f"environment worker: {message[1]}")
        return message

    def start(self, slots, seeds) -> np.ndarray:
        self._connection.send(("start", (list(slots), list(seeds))))
        return self._receive()

    def step_async(self, slots, actions: np.ndarray) -> None:
        self._connection.send(("step", (np.asarray(slots), np.asarray(actions))))
        self._waiting = True

    def step_wait(self):
        self._waiting = False
        return self._receive()

    def step(self, slots, actions: np.ndarray):
        self.step_async(slots, actions)
        return self.step_wait()

    def close(self) -> None:
        if self._process.is_alive():
            try:
                if self._waiting:
                    self._connection.recv()
                self._connection.send(("close", None))
            except (EOFError, BrokenPipeError, OSError):
                pass
            self._process.join(timeout=10)
        if self._process.is_alive():
            self._process.terminate()
        self._connection.close()
