"""The networks a request plans with (:class:`Networks`): the server's, or, where the server serves
the shipped networks and the request's cell has a gripper with shipped networks of its own (the
Robotiq 2F-85's, ``shipped_models/robotiq_2f85``), those, loaded on its first such request."""

from __future__ import annotations

import threading
from typing import Any

from asmgrasp.cell import Cell


class Networks:
    """The server's ``models`` and, where they are the shipped ones (``shipped``), the shipped networks
    of other grippers as requests ask for them, kept by the gripper's digest."""

    def __init__(self, models: Any) -> None:
        from asmgrasp.models.io import is_shipped

        self.models, self.shipped = models, is_shipped(models.source)
        self._by_gripper = {models.cell.gripper.digest(): models}
        self._loading = threading.Lock()

    def for_cell(self, cell: Cell) -> Any:
        """The networks trained for ``cell``'s gripper where there are any (the server's, or shipped
        ones), else the server's (then refused for another gripper unless the request allows it)."""
        digest = cell.gripper.digest()
        with self._loading:
            if digest not in self._by_gripper and self.shipped:
                from asmgrasp.models.io import load_models, shipped_models_dir
                from asmgrasp.models.runtime import prepare

                root = shipped_models_dir(cell)
                if root != shipped_models_dir():
                    own = load_models(root)
                    prepare([own.gqn, own.gdn, *own.iqn.values()])  # its sessions now, not in the plan's time
                    self._by_gripper[digest] = own
            return self._by_gripper.get(digest, self.models)
