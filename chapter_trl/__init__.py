"""chapter_trl: combine experience-replay techniques (CER, PER, HER) with DQN and DDPG."""

__version__ = "0.1.0"
