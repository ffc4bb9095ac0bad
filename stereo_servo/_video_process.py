"""Entry point of the video process (``python -m stereo_servo._video_process``): see
:mod:`stereo_servo.video`. It reads its start message and the states on stdin and writes one
report on stdout."""

import sys

from stereo_servo.video import serve

if __name__ == "__main__":
    sys.exit(serve(sys.stdin.buffer, sys.stdout.buffer))
