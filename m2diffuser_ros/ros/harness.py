"""Running nodes in-process over real DDS: an own rclpy context on an own domain id, a
MultiThreadedExecutor spinning in a background thread, and bounded waits.

Used by the tests, ``m2diffuser-bench node`` and the demo step. ``tiny_checkpoint`` writes a
small UNTRAINED model: it exercises the node's mechanics (loading, services, messages), never
planning quality.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node

DISCOVERY_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}  # never leave this machine


def isolated_domain_id(offset: int = 0) -> int:
    """A ROS domain id (1..200) derived from the process id, so parallel test runs do not cross-talk."""
    return 1 + (os.getpid() * 7 + offset) % 200


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, interval: float = 0.02) -> None:
    """Poll ``predicate`` until true; TimeoutError naming ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.1f} s waiting for {what}")
        time.sleep(interval)


def interrupt(proc: subprocess.Popen, timeout: float = 30.0) -> int | str:
    """Stop ``proc`` as Ctrl-C would (SIGINT); its exit code, or "killed" if it outlived ``timeout`` s."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return "killed"


class Graph:
    """An rclpy context, its executor thread and a client node (``self.client``)."""

    def __init__(self, domain_id: int | None = None, threads: int = 6, log_level: str | None = None):
        os.environ.update(DISCOVERY_ENV)
        self.domain_id = isolated_domain_id() if domain_id is None else domain_id
        self.context = Context()
        args = ["--ros-args", "--log-level", log_level] if log_level else None
        rclpy.init(args=args, context=self.context, domain_id=self.domain_id)
        self.executor = MultiThreadedExecutor(num_threads=threads, context=self.context)
        self.nodes: list[Node] = []
        self.errors: list[BaseException] = []
        self._stopping = False
        self.client = self.add(Node("m2diffuser_test_client", context=self.context))
        self._thread = threading.Thread(target=self._spin, name="ros-executor", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stopping and rclpy.ok(context=self.context):
            try:
                self.executor.spin()
            except Exception as exc:  # a callback raised: record it, keep the graph running
                if self._stopping or not rclpy.ok(context=self.context):
                    break
                self.errors.append(exc)
                traceback.print_exc()

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        time.sleep(0.3)  # let callbacks already handed to the executor's threads finish first
        node.destroy_node()

    def node_kwargs(self, parameters: dict | None = None) -> dict:
        """Keyword arguments for a node of this graph with parameter overrides."""
        from rclpy.parameter import Parameter

        return {"context": self.context,
                "parameter_overrides": [Parameter(k, value=v) for k, v in (parameters or {}).items()]}

    def call(self, service: str, srv_type, request=None, timeout: float = 60.0):
        """Call a service from the client node; TimeoutError if unanswered in ``timeout`` seconds."""
        client = self.client.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {service} not available")
            done = threading.Event()
            future = client.call_async(request or srv_type.Request())
            future.add_done_callback(lambda _: done.set())
            if not done.wait(timeout):
                raise TimeoutError(f"service {service} did not answer within {timeout:.0f} s")
            return future.result()
        finally:
            self.client.destroy_client(client)

    def call_async(self, service: str, srv_type, request=None):
        """Start a call; returns (future, done event). The client stays alive with the graph."""
        client = self.client.create_client(srv_type, service)
        if not client.wait_for_service(timeout_sec=20.0):
            raise TimeoutError(f"service {service} not available")
        done = threading.Event()
        future = client.call_async(request or srv_type.Request())
        future.add_done_callback(lambda _: done.set())
        return future, done

    def close(self) -> None:
        self._stopping = True
        # Nodes leave the executor first: an entity task that rclpy makes while it shuts down triggers its
        # already destroyed guard condition and leaves "exception was never retrieved" on stderr at exit.
        for node in list(self.nodes):
            self.executor.remove_node(node)
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)
        for node in list(self.nodes):
            node.destroy_node()
        self.nodes.clear()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Inbox:
    """Collects messages of one topic on the graph's client node."""

    def __init__(self, graph: Graph, msg_type, topic: str, qos=10):
        self.messages: list = []
        self._lock = threading.Lock()
        self.subscription = graph.client.create_subscription(msg_type, topic, self._on, qos)

    def _on(self, msg) -> None:
        with self._lock:
            self.messages.append(msg)

    def __len__(self) -> int:
        with self._lock:
            return len(self.messages)

    @property
    def last(self):
        with self._lock:
            return self.messages[-1] if self.messages else None

    def wait(self, count: int = 1, timeout: float = 20.0, what: str = "messages"):
        wait_for(lambda: len(self) >= count, timeout, f"{count} {what}")
        return self.last


def tiny_checkpoint(path: str | Path, seed: int = 0) -> Path:
    """Write a small, UNTRAINED diffusion checkpoint (node mechanics only, not planning quality)."""
    import torch

    from ..diffusion.checkpoint import save_checkpoint
    from ..diffusion.config import DiffusionConfig, DiffusionModelConfig, ModelConfig
    from ..diffusion.model import DiffusionModel

    torch.manual_seed(seed)
    model_cfg = ModelConfig(sa_centers=((64, 16), (16, 8)), sa_neighbours=(8, 4), sa_mlps=((16,), (32,)),
                            d_model=32, num_layers=1, num_heads=2, time_dim=32)
    model = DiffusionModel(DiffusionModelConfig(model=model_cfg, diffusion=DiffusionConfig(num_steps=8)))
    return save_checkpoint(path, model, {"note": "untrained test checkpoint (m2diffuser_ros.ros.harness)"})


def tiny_open_planner(path: str | Path, seed: int = 0):
    """A MotionPlanner on a fresh ``tiny_checkpoint`` at ``path``: 2 candidates, cheap guidance, every validity
    threshold open, so each request is planned and published (plumbing tests of bags and nodes)."""
    import dataclasses

    from ..bag.bench import open_planner_config
    from ..planner import MotionPlanner
    from ..planner.defaults import default_planner_config

    config = open_planner_config(default_planner_config(), num_candidates=2, refine_steps=0, inner_steps=1, scale=1.0,
                                 grad_clip=0.1)
    return MotionPlanner.from_checkpoint(tiny_checkpoint(path), dataclasses.replace(config, seed=seed))
