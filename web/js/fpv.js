// The first-person view on a canvas: the RGB frame with the water mask laid over it
// (a translucent blue where the segmenter sees water). Shared by the overseer's live
// view and the annotator's scrubber.

const MASK_RGB = [40, 150, 255];
const MASK_ALPHA = 110; // of 255: the river stays readable under the tint

/** Decode image bytes (JPEG / PNG) into something drawImage accepts. */
export async function decodeImage(bytes, type) {
  const blob = bytes instanceof Blob ? bytes : new Blob([bytes], { type });
  return createImageBitmap(blob);
}

export class FpvView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.rgb = null;
    this.mask = null; // an offscreen canvas holding the tinted mask
    this.showMask = true;
  }

  setRgb(image) {
    this.rgb = image;
    this.draw();
  }

  /** Turn a grey 0/255 mask image into the tinted overlay once, then redraw. */
  setMask(image) {
    const off = document.createElement("canvas");
    off.width = image.width;
    off.height = image.height;
    const octx = off.getContext("2d");
    octx.drawImage(image, 0, 0);
    const data = octx.getImageData(0, 0, off.width, off.height);
    const px = data.data;
    for (let i = 0; i < px.length; i += 4) {
      const water = px[i] >= 128;
      px[i] = MASK_RGB[0];
      px[i + 1] = MASK_RGB[1];
      px[i + 2] = MASK_RGB[2];
      px[i + 3] = water ? MASK_ALPHA : 0;
    }
    octx.putImageData(data, 0, 0);
    this.mask = off;
    this.draw();
  }

  toggleMask() {
    this.showMask = !this.showMask;
    this.draw();
    return this.showMask;
  }

  clear() {
    this.rgb = null;
    this.mask = null;
    this.draw();
  }

  draw() {
    const { ctx, canvas } = this;
    ctx.fillStyle = "#000";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (this.rgb) ctx.drawImage(this.rgb, 0, 0, canvas.width, canvas.height);
    if (this.showMask && this.mask) {
      // Nearest-neighbour keeps the 128x128 mask's pixels honest (no invented edges).
      ctx.imageSmoothingEnabled = false;
      ctx.drawImage(this.mask, 0, 0, canvas.width, canvas.height);
      ctx.imageSmoothingEnabled = true;
    }
  }
}
