// placeholder until the paper view lands
export class PaperView {
  constructor(root) { this.root = root; }
  async refresh() {}
}
