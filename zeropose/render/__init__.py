"""Offscreen rendering (pyrender), template viewpoints, and the crop shared by templates and scenes."""

from zeropose.render.crop import Crop, crop_square, crop_square_box, mask_bounds
from zeropose.render.renderer import Renderer, RenderOutput, SceneRender
from zeropose.render.viewpoints import template_poses, viewpoint_directions

__all__ = ["Crop", "crop_square", "crop_square_box", "mask_bounds", "Renderer", "RenderOutput", "SceneRender", "template_poses", "viewpoint_directions"]
