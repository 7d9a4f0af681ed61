"""Planner answers checked off the control thread (no rclpy).

Checking an answer (its samples against the model, its digest) can take
long for a large one; on the control thread it would stall the lock-step or
the composed loop.  One worker thread checks; the control thread takes the
checked answers when it is woken.  A failed call or a malformed answer is a
failed request, an answer that cannot be checked a rejected plan: never the
node's end nor a request in flight for ever.  Used by the driver node and the
composed engine node alike.
"""
from __future__ import annotations

import queue
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

from .plan_client import CheckedAnswer, PlanClient


class AnswerChecks:
    def __init__(self, plans: PlanClient, to_answer: Callable, wake: Callable[[], None] = lambda: None):
        """``to_answer(response, request)``: the service response as a PlanAnswer; ``wake``: called
        (on the worker thread) when a checked answer is waiting."""
        self.plans, self._to_answer, self._wake = plans, to_answer, wake
        self._pool = ThreadPoolExecutor(1, thread_name_prefix='plan_check')
        self._checked: queue.SimpleQueue = queue.SimpleQueue()     # (request, CheckedAnswer)

    def on_done(self, fut, r):
        """The service call's done callback (``fut.result()`` is the response)."""
        try:
            answer = self._to_answer(fut.result(), r)
        except Exception as e:  # noqa: BLE001 - a failed call or a malformed answer is a failed request
            self.plans.failed(r, e, time.monotonic())
            return
        try:
            self._pool.submit(self._check, r, answer)
        except RuntimeError:     # stopping: the pool is shut down
            pass

    def _check(self, r, answer):          # on the worker thread
        try:
            checked = self.plans.check(r, answer)
        except Exception as e:  # noqa: BLE001 - an unexpected answer is a rejected plan, never a lost request
            checked = CheckedAnswer(answer, error=f'could not check the plan: {e!r}')
        self._checked.put((r, checked))
        self._wake()

    def accept_ready(self, after: Callable[[], None] = lambda: None) -> None:
        """On the control thread: hand every checked answer to the plan client (``after`` each)."""
        while not self._checked.empty():
            r, checked = self._checked.get()
            self.plans.accept(r, checked, time.monotonic())
            after()

    def shutdown(self):
        self._pool.shutdown(wait=False, cancel_futures=True)
