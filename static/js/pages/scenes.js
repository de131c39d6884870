// #/scenes: every scene with its first view, and a form to upload a scene file.

import { getJSON, postFile, viewPath, lazyImages } from '../api.js';
import { h, clear, fmtBytes, timeElement, errorBox } from '../dom.js';
import { forgetScenes } from '../common.js';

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
  const message = h('div', { class: 'form-message', 'aria-live': 'polite' });
  const submit = h('button', { type: 'submit', class: 'button primary' }, 'Upload scene');
  const form = h(
    'form',
    { class: 'panel upload-form', id: 'scene-upload' },
    h('h2', {}, 'Upload a scene'),
    h('div', { class: 'field' }, h('label', { for: 'scene-file' }, 'Scene file'), input,
      h('p', { id: 'scene-file-help', class: 'help' }, 'A native .zip or .tar.gz archive, or a Zhu et al. .h5 dump.')),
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
      const answer = await postFile('/scenes', 'file', file, { signal: ctx.signal });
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
