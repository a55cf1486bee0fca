"""Recording episodes to watch them afterwards: MP4 videos of the rendered frames and Foxglove
MCAP files of everything the robot received and believed, on the simulated clock.

* :class:`RecordEpisodes` — a Gymnasium wrapper that writes one file of each kind per episode;
* :class:`VideoWriter` — H.264 MP4 frame by frame (imageio with imageio-ffmpeg's ffmpeg), encoded on
  a writer thread while the caller steps on;
* :class:`EpisodeMcap` — one episode's MCAP with the Foxglove schemas (map, poses, particles,
  scans, camera images and detections, the cameras' calibrated views, rewards), fed by the
  robot's runtime as a :class:`filters.runtime.RuntimeListener` and by the wrapper after each step.

The heavy dependencies (imageio, foxglove-sdk) are imported when a recorder is made.
"""

from coopmcl_env.recording.episodes import RecordEpisodes, RecordingCost
from coopmcl_env.recording.foxglove_mcap import MCAP_TOPICS, EpisodeMcap
from coopmcl_env.recording.video import VideoWriter

__all__ = ["MCAP_TOPICS", "EpisodeMcap", "RecordEpisodes", "RecordingCost", "VideoWriter"]
