# cpgrl learner: StatefulSet (one replica) with a PVC for checkpoints; restarts resume.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: cpgrl-learner
  labels: {app: cpgrl, role: learner}
spec:
  serviceName: cpgrl-learner
  replicas: 1
  selector:
    matchLabels: {app: cpgrl, role: learner}
  template:
    metadata:
      labels: {app: cpgrl, role: learner}
    spec:
      terminationGracePeriodSeconds: 120
      containers:
        - name: learner
          image: cpgrl:latest
          workingDir: /opt/cpgrl
          command: ["/opt/cpgrl/bin/learner", "serve", "--config", "configs/train/forward_cpu.toml",
                    "--connect", "tcp/cpgrl-router:7447", "--run", "forward-cluster",
                    "--out", "/data/runs/forward-cluster", "--resume", "--quiet"]
          volumeMounts:
            - name: runs
              mountPath: /data
          resources:
            requests: {cpu: "2", memory: 2Gi}
  volumeClaimTemplates:
    - metadata:
        name: runs
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 10Gi
