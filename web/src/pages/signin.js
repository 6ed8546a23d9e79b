// Sign-in: paste a bearer token; GET /farm validates it, GET /whoami gives the role.
import { busy, field, h, showProblem } from '../dom.js';
import { signIn, storedToken } from '../store.js';

export function render({ params, onSignedIn }) {
  const token = h('input', {
    name: 'token', type: 'password', testid: 'signin-token', autocomplete: 'current-password', required: true,
    placeholder: 'paste your access token', spellcheck: 'false', autocapitalize: 'off', value: storedToken() || '',
  });
  const show = h('input', { type: 'checkbox', testid: 'signin-show', onchange: () => { token.type = show.checked ? 'text' : 'password'; } });
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'signin-submit' }, 'Sign in');
  const form = h('form', {
    class: 'form signin-form', testid: 'signin-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const t = token.value.trim();
      if (!t) {
        showProblem(form, { title: 'Token required', detail: 'paste the token you were given', errors: [{ pointer: '/token', detail: 'required' }] });
        return;
      }
      busy(submit, async () => {
        try {
          await signIn(t);
        } catch (err) {
          if (err.status === 401) {
            err.title = 'Token refused';
            err.detail = err.detail || 'the gateway does not know this token';
            err.errors = [{ pointer: '/token', detail: 'not a valid token' }];
          }
          throw err;
        }
        onSignedIn(params.next);
      }, form);
    },
  },
  field('Access token', token, 'Kept only in this browser tab (session storage) until you sign out or close it.'),
  h('label', { class: 'check' }, show, ' show token'),
  h('div', { class: 'actions' }, submit));
  setTimeout(() => token.focus(), 0);
  return {
    el: h('section', { class: 'signin', testid: 'page-signin' },
      h('div', { class: 'card signin-card' },
        h('h1', {}, 'Feeder dashboard'),
        h('p', { class: 'muted' }, 'Sign in with the token an administrator made for you.'),
        form)),
  };
}
