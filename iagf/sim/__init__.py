"""The simulated Panda on a desk: scene, controller, grasp primitive and the arm that owns them."""
