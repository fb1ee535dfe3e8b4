// JPEG encoder off the render loop: takes one camera frame (a VideoFrame or an ImageBitmap),
// draws it on an OffscreenCanvas and answers with the JPEG bytes (transferred, not copied). One
// message in, one out: {id, frame, quality} -> {id, jpeg: ArrayBuffer} or {id, error: string}.

let canvas = null;
let ctx = null;

self.onmessage = async ({ data }) => {
  const { id, frame, quality } = data;
  try {
    const width = frame.displayWidth ?? frame.width;
    const height = frame.displayHeight ?? frame.height;
    if (!canvas || canvas.width !== width || canvas.height !== height) {
      canvas = new OffscreenCanvas(width, height);
      ctx = canvas.getContext('2d');
    }
    ctx.drawImage(frame, 0, 0, width, height);
    frame.close();
    const blob = await canvas.convertToBlob({ type: 'image/jpeg', quality });
    const jpeg = await blob.arrayBuffer();
    self.postMessage({ id, jpeg }, [jpeg]);
  } catch (err) {
    frame.close();
    self.postMessage({ id, error: `${err.name}: ${err.message}` });
  }
};
