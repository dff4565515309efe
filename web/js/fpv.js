// The first-person view on a canvas: the RGB frame with the water mask laid over it
// (a cyan fill and outline where the segmenter sees water). Shared by the overseer's live
// view and the annotator's scrubber.

// Water is usually blue already, so a blue tint would vanish: the mask is drawn as a
// light cyan fill with an opaque outline at its edge, visible on any background.
const FILL_RGBA = [0, 230, 255, 80];
const EDGE_RGBA = [0, 255, 255, 255];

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
    const w = off.width;
    const h = off.height;
    const water = new Uint8Array(w * h);
    for (let i = 0; i < w * h; i += 1) water[i] = px[i * 4] >= 128 ? 1 : 0;
    for (let y = 0; y < h; y += 1) {
      for (let x = 0; x < w; x += 1) {
        const i = y * w + x;
        let rgba = [0, 0, 0, 0];
        if (water[i]) {
          const edge =
            (x > 0 && !water[i - 1]) || (x < w - 1 && !water[i + 1]) ||
            (y > 0 && !water[i - w]) || (y < h - 1 && !water[i + w]);
          rgba = edge ? EDGE_RGBA : FILL_RGBA;
        }
        px.set(rgba, i * 4);
      }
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
