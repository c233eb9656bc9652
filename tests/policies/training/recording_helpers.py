"""Write in-memory episodes (``policies.training.data.Episode``) as a real recording, for the
tests."""

from assistron.recording import EpisodeWriter, default_features


def add_episodes(writer: EpisodeWriter, episodes) -> None:
    """Each episode's frames through ``writer.add_frame``, then ``save_episode``."""
    for e in episodes:
        for k in range(len(e)):
            writer.add_frame(
                {
                    "observation.images.exterior": e.images["exterior"][k],
                    "observation.images.wrist": e.images["wrist"][k],
                    "observation.state": e.state[k],
                    "action": e.action[k],
                    "gripper_state": e.state[k, 7:8],
                    "control_mode": "EXPERT",
                }
            )
        writer.save_episode(e.task)


def write_recording(root, episodes) -> None:
    """A new recording at ``root`` holding ``episodes`` (15 fps, their image size)."""
    shape = episodes[0].images["exterior"].shape[1:]
    with EpisodeWriter(root, fps=15, features=default_features(shape)) as w:
        add_episodes(w, episodes)
