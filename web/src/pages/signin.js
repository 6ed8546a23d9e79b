// Sign-in: paste a bearer token; GET /farm validates it, GET /whoami gives the role.
import { busy, field, h, showProblem } from '../dom.js';
import { t } from '../i18n/index.js';
import { signIn, storedToken } from '../store.js';

export function render({ params, onSignedIn, languageSelect }) {
  const token = h('input', {
    name: 'token', type: 'password', testid: 'signin-token', autocomplete: 'current-password', required: true,
    placeholder: t('signin.placeholder'), spellcheck: 'false', autocapitalize: 'off', value: storedToken() || '',
  });
  const show = h('input', { type: 'checkbox', testid: 'signin-show', onchange: () => { token.type = show.checked ? 'text' : 'password'; } });
  const submit = h('button', { type: 'submit', class: 'btn btn-primary', testid: 'signin-submit' }, t('signin.submit'));
  const form = h('form', {
    class: 'form signin-form', testid: 'signin-form', novalidate: true,
    onsubmit: (e) => {
      e.preventDefault();
      const value = token.value.trim();
      if (!value) {
        showProblem(form, { title: t('signin.required'), detail: t('signin.requiredDetail'), errors: [{ pointer: '/token', detail: t('common.required') }] });
        return;
      }
      busy(submit, async () => {
        try {
          await signIn(value);
        } catch (err) {
          if (err.status === 401) {
            err.title = t('signin.refused');
            err.detail = err.detail || t('signin.refusedDetail');
            err.errors = [{ pointer: '/token', detail: t('signin.invalid') }];
          }
          throw err;
        }
        onSignedIn(params.next);
      }, form);
    },
  },
  field(t('signin.token'), token, t('signin.tokenHint')),
  h('label', { class: 'check' }, show, ' ', t('signin.show')),
  h('div', { class: 'actions' }, submit));
  setTimeout(() => token.focus(), 0);
  return {
    el: h('section', { class: 'signin', testid: 'page-signin' },
      h('div', { class: 'card signin-card' },
        h('div', { class: 'signin-head' }, h('h1', {}, t('signin.heading')), languageSelect ? languageSelect() : null),
        h('p', { class: 'muted' }, t('signin.explain')),
        form)),
  };
}
