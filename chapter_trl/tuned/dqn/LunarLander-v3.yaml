# LunarLander-v3 and its goal version: rl-baselines3-zoo gives LunarLander the same DQN
# hyperparameters as Acrobot-v1 (its file says what they are).
same_as: Acrobot-v1
