"""Point-cloud fusion and top-down projection."""
from cliport6d.perception.topdown import PointCloud, TopDown, backproject, fuse, fuse_reference, fuse_views, merge_views

__all__ = ["PointCloud", "TopDown", "backproject", "fuse", "fuse_reference", "fuse_views", "merge_views"]
