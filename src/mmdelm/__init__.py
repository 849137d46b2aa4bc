"""mmdelm: robotic grasp recognition with a multi-modal deep extreme learning machine."""

__version__ = "0.1.0"
