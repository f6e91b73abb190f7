"""Challenge submissions from saved predictions: AV2 (parquet, av2's `ChallengeSubmission`) and WOMD
(`MotionChallengeSubmission` proto). ``python -m unitraj_awta.submission {av2,womd} ...``."""

from unitraj_awta.submission.common import load_predictions

__all__ = ["load_predictions"]
