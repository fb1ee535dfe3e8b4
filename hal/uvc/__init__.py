"""A plain UVC webcam (or a video file) read through OpenCV's ``VideoCapture``: colour only."""
