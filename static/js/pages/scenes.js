// #/scenes: every scene with its first view, and a form to upload a scene file or a capture
// with its build options.

import { getJSON, postFile, viewPath, lazyImages } from '../api.js';
import { h, clear, fmtBytes, timeElement, errorBox } from '../dom.js';
import { forgetScenes } from '../common.js';

/** The capture build options the form offers: query parameter, label, help, input range. */
const CAPTURE_OPTIONS = [
  ['capture_fov', 'Camera field of view (°)', 'Horizontal, of the camera that took an odometry log (poses.csv) with no camera.json.', { min: 10, max: 170 }],
  ['camera_height', 'Camera height (m)', 'Above the floor: places an odometry log with no height column; scales a COLMAP model whose points show the floor.', { min: 0.01, max: 10 }],
  ['meters_per_unit', 'Metres per unit', 'Of the capture’s coordinates: a COLMAP model has no units of its own.', { min: 0 }],
  ['grid', 'Grid (m)', 'Cell size: how far one move goes (default 0.5).', { min: 0.05, max: 5 }],
  ['fov', 'Views’ field of view (°)', 'Horizontal, of the robot’s camera: the capture is cropped to it (default: the capture’s).', { min: 10, max: 170 }],
];

export async function render(root, ctx) {
  ctx.setTitle('Scenes');
  const { scenes } = await getJSON('/scenes', { signal: ctx.signal });
  const images = lazyImages(ctx.signal);

  const input = h('input', {
    type: 'file',
    id: 'scene-file',
    name: 'file',
    required: true,
    accept: '.zip,.tar.gz,.tgz,.h5,.hdf5,application/zip,application/gzip,application/x-hdf5',
    'aria-describedby': 'scene-file-help',
  });
  // A capture's build options, sent as the query parameters of POST /scenes (openapi.yaml
  // gives their ranges); empty ones are left out, so the server's defaults apply.
  const optionInputs = CAPTURE_OPTIONS.map(([name, label, help, range]) => {
    const input = h('input', { type: 'number', id: `capture-${name}`, name, step: 'any', ...range, 'aria-describedby': `capture-${name}-help` });
    return [name, input, h('div', { class: 'field' }, h('label', { for: `capture-${name}` }, label), input, h('p', { id: `capture-${name}-help`, class: 'help' }, help))];
  });
  const captureOptions = h(
    'fieldset',
    { id: 'capture-options' },
    h('legend', {}, 'Capture build options'),
    h('p', { class: 'help' }, 'For a walk-through capture only (a zip of transforms.json, a COLMAP model or poses.csv with its images); leave empty for a scene file. The server says at once which one a capture needs.'),
    h('div', { class: 'field-grid' }, optionInputs.map(([, , field]) => field)),
  );
  const message = h('div', { class: 'form-message', 'aria-live': 'polite' });
  const submit = h('button', { type: 'submit', class: 'button primary' }, 'Upload scene');
  const form = h(
    'form',
    { class: 'panel upload-form', id: 'scene-upload' },
    h('h2', {}, 'Upload a scene'),
    h('div', { class: 'field' }, h('label', { for: 'scene-file' }, 'Scene file'), input,
      h('p', { id: 'scene-file-help', class: 'help' }, 'A native .zip or .tar.gz archive, a Zhu et al. .h5 dump, or a walk-through capture as .zip or .tar.gz.')),
    captureOptions,
    h('div', { class: 'form-actions' }, submit),
    message,
  );
  form.addEventListener('submit', async (event) => {
    event.preventDefault();
    const file = input.files[0];
    clear(message);
    if (!file) {
      message.append(errorBox('Choose a scene file first.'));
      input.focus();
      return;
    }
    submit.disabled = true;
    message.append(h('p', { class: 'muted' }, `Uploading ${file.name} (${fmtBytes(file.size)})…`));
    try {
      const query = new URLSearchParams();
      for (const [name, input] of optionInputs) if (input.value.trim() !== '') query.set(name, input.value.trim());
      const path = query.size ? `/scenes?${query}` : '/scenes';
      const answer = await postFile(path, 'file', file, { signal: ctx.signal });
      forgetScenes();
      // A capture is answered with the job that builds its scene.
      location.hash = answer.kind === 'capture' ? `#/jobs/${answer.id}` : `#/scenes/${answer.id}`;
    } catch (error) {
      if (ctx.signal.aborted) return;
      clear(message).append(errorBox(error, 'The scene was refused'));
      submit.disabled = false;
    }
  });

  const list = h(
    'ul',
    { class: 'scene-cards' },
    scenes.map((scene) => {
      const img = h('img', { alt: '', width: scene.view_width, height: scene.view_height, class: 'thumb' });
      images.observe(img, viewPath(scene.id, 0));
      return h(
        'li',
        { class: 'scene-card', dataset: { sceneId: scene.id } },
        h(
          'a',
          { href: `#/scenes/${scene.id}` },
          img,
          h('span', { class: 'scene-name' }, scene.name),
          h('span', { class: 'muted' }, `${scene.states} states · ${scene.view_width}×${scene.view_height} · ${scene.source_format}`),
        ),
        h('span', { class: 'muted sub' }, 'Added ', timeElement(scene.created_at)),
      );
    }),
  );

  clear(root).append(
    h('div', { class: 'page-head' }, h('h1', {}, 'Scenes')),
    scenes.length ? list : h('p', { class: 'empty' }, 'No scenes yet: upload one below.'),
    form,
  );
}
