"""The dataset layer: frame sources (images, folders, MOTChallenge sequences, videos, cameras and streams),
MOTChallenge sequences and text files, JPEG coding, and live sources that reconnect."""
