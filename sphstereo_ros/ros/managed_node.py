"""managed_disparity_node: disparity_node as a lifecycle (managed) node, for stacks that
bring their nodes up with a lifecycle manager (Nav2's); docs/node.md, "Managed node".

The node is the same (:class:`~sphstereo_ros.ros.disparity_node.DisparityCore`); the
lifecycle decides when it exists and when it works:

- **unconfigured** (at start): the parameters are declared and checked (a bad value still
  stops the process with one line) and may be set; nothing else exists;
- **configure**: builds the pipeline, publishers, diagnostics and the worker from the
  parameters as they are now (a value the rig or the backend refuses fails the
  transition with one log line; the node stays unconfigured);
- **activate**: subscribes the cameras (while an output has a subscriber, with ``lazy``)
  and publishes;
- **deactivate**: stops taking images; a frame in flight is not published; diagnostics go
  on, saying ``Idle: not active (lifecycle), not taking images`` (and ``Lifecycle
  state``);
- **cleanup** and **shutdown**: stop the worker and free everything configure built.
"""
from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

from ..params import NODE_NAME
from .disparity_node import DisparityCore
from .spin import spin_node


class ManagedDisparityNode(DisparityCore, LifecycleNode):
    """disparity_node as a lifecycle node; keyword arguments go to ``LifecycleNode``.

    Raises:
        ConfigError: a parameter value that is not allowed (the node is destroyed).
    """

    _active = False

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._declare_parameters()
        except BaseException:
            LifecycleNode.destroy_node(self)
            raise

    def _lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self._build(self._values)
        except Exception as exc:  # ConfigError, a rig the values make invalid, no memory
            self.get_logger().error(f'configure failed: {" ".join(str(exc).split())}')
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info('configured: the pipeline is built; activate to take images')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._active = True
        self._check_demand()
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self._active = False
        self._check_demand()  # images no longer taken
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._free()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._free()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        self._free()
        return TransitionCallbackReturn.SUCCESS

    def _free(self) -> None:
        self._active = False
        self._stop_built()
        self._destroy_built()

    def destroy_node(self) -> None:
        """Stop the worker (within a second), then destroy the node."""
        self._stop_built()
        super().destroy_node()


def main(args=None) -> int:
    """Console script ``managed_disparity_node``: as ``disparity_node``'s main."""
    return spin_node(ManagedDisparityNode, NODE_NAME, args,
                     still_busy=lambda node: node.worker_busy)
