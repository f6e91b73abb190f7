"""Models: each is an `nn.Module` whose forward(Batch) returns a `Prediction` with all its queries, and
whose select_modes(pred, k=6) gives the k modes that metrics and submissions use."""

from unitraj_awta.models.mtr import MTR
from unitraj_awta.models.nms import batch_nms
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.wayformer import Wayformer
from unitraj_awta.models.wayformer_polyline import WayformerPolyline

__all__ = ["MTR", "Prediction", "Wayformer", "WayformerPolyline", "batch_nms"]
